"""``import sphjax`` and ``sphjax --help`` load no JAX; the names load on first use."""

import subprocess
import sys


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def test_import_and_help_load_no_jax():
    assert _python("import sys, sphjax; print('jax' in sys.modules)") == "False"
    code = (
        "import sys; from sphjax import cli\n"
        "try: cli.main(['run', '--help'])\n"
        "except SystemExit: pass\n"
        "print('jax' in sys.modules, file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stderr.strip() == "False", out.stderr[-2000:]


def test_first_use_switches_jax_to_float64_whatever_was_imported_first():
    for first in ("import sphjax; import jax", "import jax; import sphjax"):
        assert _python(f"{first}; import jax.numpy as jnp; print(jnp.ones(1).dtype)") == "float64"


def test_sweep_stays_the_function_when_its_module_is_imported():
    code = (
        "import sphjax; from sphjax.running.sweep import stack; import sphjax.running.sweep\n"
        "print(callable(sphjax.sweep), sphjax.sweep.__module__, sphjax.state.FLUID)"
    )
    assert _python(code) == "True sphjax.running.sweep 0"
