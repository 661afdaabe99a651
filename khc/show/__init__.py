"""Pictures of worlds and runs (``khc show``)."""
