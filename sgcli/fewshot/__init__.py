"""Few-shot classification: embedders behind one interface, masked crops, prototypes and ranking."""
