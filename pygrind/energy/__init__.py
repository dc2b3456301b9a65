"""pygrind.energy"""
