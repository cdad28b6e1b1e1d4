"""coafp.constraints: limits, singularity measures, workspaces, AFP process limits and collision."""
