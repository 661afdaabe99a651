"""POMDP model, Cassandra I/O."""
