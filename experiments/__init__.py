"""coafp.experiments: the thesis's tests and the comparisons; each module has a ``run()``."""
