"""Task requests: hierarchical policies, environments, episodes and their metrics."""
