"""pygrind.breakage"""
