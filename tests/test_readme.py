"""The README's example runs as printed and its gradient matches finite differences."""
import pathlib
import re

import jax
import numpy as np

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def _example_source():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    return blocks[0]


def test_readme_example_runs_and_its_gradient_is_right(capsys):
    src = _example_source()
    assert len([l for l in src.splitlines() if l.strip()]) <= 16
    ns = {}
    exec(compile(src, str(README), "exec"), ns)
    out = capsys.readouterr().out
    assert out.strip(), "the example prints its result"
    loss, kp = jax.jit(ns["loss"]), ns["gains"].kp
    g = jax.grad(ns["loss"])(kp)
    h = 1e-3 * np.asarray(kp)
    for i in range(kp.shape[0]):
        fd = (loss(kp.at[i].add(h[i])) - loss(kp.at[i].add(-h[i]))) / (2 * h[i])
        np.testing.assert_allclose(g[i], fd, rtol=1e-4)
    assert np.all(np.asarray(g) < 0)  # stiffer position gain, smaller error, under this mismatch
