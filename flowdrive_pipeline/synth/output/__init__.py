"""What the generator writes: a simulated log as OpenScene frame dicts, scenario tags read back
from the logged frames, synthetic scene pickles of follow-up scenes, and scene preview figures."""
