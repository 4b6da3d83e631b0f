"""wam.plan"""
