"""pygrind.liberation"""
