"""``python -m experiments.benchmark``: another name for ``python -m experiments.benchmarks`` (the
toolkit beside MuJoCo, Pinocchio and SciPy in one run, with its targets table); same options."""
from experiments.benchmarks.__main__ import main

if __name__ == "__main__":
    main()
