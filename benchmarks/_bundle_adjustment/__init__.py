"""The parts of benchmarks/bundle_adjustment.py: config, problems, solvers (the child processes), runner (the
parent's runs and checks) and report."""
