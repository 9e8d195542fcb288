"""``python -m experiments.tuning_comparison``: see the package docstring."""
import sys

from experiments.tuning_comparison.run import build_parser, main
from tuning.argtypes import run_main

sys.exit(run_main(main, build_parser))
