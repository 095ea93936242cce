"""aermani.models"""
