"""The parts of benchmarks/two_view.py: config (settings), scenes, methods, cells (runs and targets), report."""
