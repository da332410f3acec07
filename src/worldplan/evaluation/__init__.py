"""Running agents and models against the real game and inside the model: dreams, play, benchmarks."""
