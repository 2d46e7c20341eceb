"""Dataset readers, records, splits, the episode sampler and the synthetic generator."""
