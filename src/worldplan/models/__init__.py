"""The world model: ConvVAE for vision, MDRNN for memory and prediction."""
