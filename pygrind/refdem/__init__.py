"""pygrind.refdem"""
