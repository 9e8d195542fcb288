"""``python -m experiments.monte_carlo``: see the package docstring."""
import sys

from experiments.monte_carlo.run import main

sys.exit(main())
