"""aermani.data"""
