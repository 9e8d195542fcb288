"""``python -m experiments.monte_carlo``: see the package docstring."""
import sys

from experiments.monte_carlo.run import build_parser, main
from tuning.argtypes import run_main

sys.exit(run_main(main, build_parser))
