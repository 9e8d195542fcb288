"""``python -m experiments.rrc_nn_tsmc``: see the package docstring."""
from experiments.rrc_nn_tsmc.run import main

main()
