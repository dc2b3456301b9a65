"""pygrind.engine"""
