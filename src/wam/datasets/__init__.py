"""wam.datasets"""
