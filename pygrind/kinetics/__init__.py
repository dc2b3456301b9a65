"""pygrind.kinetics"""
