"""worldplan: evolutionary planning on a learned world model of CarRacing-v3."""

__version__ = "0.1.0"
