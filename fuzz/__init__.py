"""Fuzz targets for khc's front ends (issue 20, item 3); docs/fuzzing.md says how to run them."""
