"""The hierarchy of POMDPs (paper section 5.2): SST, abstract actions, the .hpomdp artefact."""
