"""The named presets (``--preset NAME``): TOML files read by the config loader.

May import: nothing (no code).
"""
