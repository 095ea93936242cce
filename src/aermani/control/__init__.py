"""aermani.control"""
