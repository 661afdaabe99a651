"""Task requests: hierarchical policies, environments, episodes and their metrics."""

#: The belief at the goal a run must reach before it may end (docs/run.md, "Arriving"). Here,
#: not in ``policy``, so that the CLI can show it without importing numpy.
CONFIDENCE = 0.95
