"""wam.schemas"""
