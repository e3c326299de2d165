"""The benchmark of the whole pipeline: rollouts in the MuJoCo skill suite, the paper's tables."""
