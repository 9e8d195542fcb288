"""``python -m experiments.ups_pu_comparison``: see the package docstring."""
from experiments.ups_pu_comparison.run import main

main()
