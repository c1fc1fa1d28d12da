"""What the generator writes: navsim log pickles and their frames, scenario tags read back from
the logged frames, synthetic scene pickles of follow-up scenes, and scene preview figures."""
