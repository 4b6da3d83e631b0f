"""wam.train"""
