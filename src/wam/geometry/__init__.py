"""wam.geometry"""
