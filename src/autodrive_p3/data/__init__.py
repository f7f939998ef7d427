"""Real dataset formats -> P3 samples, prompts, CoT, and the Parquet store."""
