"""Zero-shot segmentators behind one interface, and the paper's candidate filter."""
