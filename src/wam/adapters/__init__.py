"""wam.adapters"""
