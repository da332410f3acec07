"""The world model (SPEC parts 3-4): ConvVAE for vision, MDRNN for memory and prediction."""
