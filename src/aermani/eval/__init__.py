"""aermani.eval"""
