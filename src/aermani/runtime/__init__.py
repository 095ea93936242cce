"""aermani.runtime"""
