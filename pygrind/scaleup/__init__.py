"""pygrind.scaleup"""
