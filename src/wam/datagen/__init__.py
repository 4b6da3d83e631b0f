"""wam.datagen"""
