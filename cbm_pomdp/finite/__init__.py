"""finite"""
