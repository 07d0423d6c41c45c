"""Actions: a dataset's statistics (stats.py, numpy only), OpenVLA's BOUNDS_Q99 normalization (normalizer.py)
and its 256-bin discretization into tokens (tokenizer.py). Import from the module itself: this package imports
nothing, so what needs only the statistics (a store, its writers' worker processes) does not import torch."""
