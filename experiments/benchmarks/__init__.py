"""Benchmarks (performance only; correctness lives in tests/).

    python -m experiments.benchmarks              # the toolkit beside MuJoCo, Pinocchio, SciPy (umbrella)
    python -m experiments.benchmarks.dynamics     # one dynamics evaluation per robot (3UPS/PU, 3-RRC)
    python -m experiments.benchmarks.monte_carlo  # Monte-Carlo throughput vs chunk size and device count

``harness`` holds the timing/compile/memory/subprocess helpers they share;
``closed_loop`` and ``peers`` the workers of the umbrella run, ``tables`` its
summary and markdown table.
"""
