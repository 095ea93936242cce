"""aermani.sim"""
