"""Age-Fitness Pareto Optimization: a pure ask/tell core with no I/O."""
