"""The one numba/NumPy switch (poda_hw.compiled.backend): PODA_HW_NO_NUMBA, numba imported in one place
only, and the on-disk cache keyed on every kernel source, so an edit to a helper in another module
recompiles the kernels that call it."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import poda_hw
from poda_hw.compiled import backend

PACKAGE = Path(poda_hw.__file__).parent


def test_no_numba_switch_selects_every_fallback_and_never_imports_numba():
    code = ("import sys; from poda_hw import ConnectorSolver, LegSolver, load_figure; "
            "from poda_hw.compiled import backend, body_kernels as bk; f = load_figure('biped'); "
            "print(backend.HAVE_NUMBA, LegSolver(f).backend, ConnectorSolver(f.legs[0]).backend, "
            "bk.kernels().name, 'numba' in sys.modules)")
    env = dict(os.environ, PODA_HW_NO_NUMBA="1")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "numpy", "numpy", "numpy", "False"]


@pytest.mark.skipif(not backend.HAVE_NUMBA, reason="numba not installed")
@pytest.mark.slow
def test_the_kernels_load_without_numbas_set_up_and_scipy_linalg_imports_after():
    """A new process's first engine frame, its kernels loaded from the install's cache, does not import
    scipy.linalg (numba's BLAS probe, 0.2 s: issue 18's cold start) nor set numba's compiler up (its
    registries: numba.np.arraymath, 0.23 s), nor numba.np.arrayobj (a kernel's array copy: its shape
    error's module, 60 ms) nor numpy.ma (numba's typing of an array asks whether it is a masked one,
    35 ms); numba still compiles a new function after (one allocating an array: numba's runtime, loaded
    from the cache, links into it) and still refuses a masked array, and scipy.linalg still imports. A
    numba version the load was not checked against (`backend.CHECKED_NUMBA`) takes numba's public path:
    its compiler set up, the same frame."""
    code = ("import sys; from poda_hw import Engine, load_figure; from poda_hw.compiled import backend, leg_kernels; "
            "backend.CHECKED_NUMBA = tuple(sys.argv[1:]) or backend.CHECKED_NUMBA; "
            "f = Engine(load_figure('servo_quadruped')).step(); "
            "print(sum(leg_kernels.nb_track_block.stats.cache_hits.values()) > 0, "
            "'scipy.linalg' in sys.modules, 'numba.np.arraymath' in sys.modules, "
            "'numba.np.arrayobj' in sys.modules, 'numpy.ma' in sys.modules, repr(float(f.q.sum()))); "
            "import numba, numpy as np; print(numba.njit(lambda n: np.ones(n).sum())(42)); "
            "from numba.core.errors import NumbaTypeError\n"
            "try: numba.njit(lambda a: a)(np.ma.masked_array([1.0]))\n"
            "except NumbaTypeError as e: print('refused:MaskedArray' if 'MaskedArray' in str(e) else e)\n"
            "import scipy.linalg; print(scipy.linalg.norm([3.0, 4.0]))")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PODA_HW_NO_NUMBA")}
    # numba's own path first (it fills the install's cache if that is empty)
    public = subprocess.run([sys.executable, "-c", code, "0.0.0-none"], env=env, capture_output=True, text=True,
                            check=True, timeout=600).stdout.split()
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                          timeout=300).stdout.split()
    assert done == ["True", "False", "False", "False", "False", public[5], "42.0", "refused:MaskedArray", "5.0"]
    assert public[1:3] == ["True", "True"]


def test_only_the_backend_imports_numba():
    importers = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
                       if re.search(r"^\s*(import numba|from numba)", p.read_text(), re.M))
    assert importers == ["compiled/backend.py"]


def test_a_refused_back_end_names_the_choices():
    with pytest.raises(ValueError, match="'numba' or 'numpy'"):
        backend.use_numba("fortran")


def test_the_cache_key_follows_every_kernel_source(tmp_path):
    copy = tmp_path / "poda_hw"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    code = "import poda_hw.compiled.backend as b; print(b.source_key())"
    env = dict(os.environ, PYTHONPATH=str(tmp_path))

    def key():
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              check=True, cwd=tmp_path).stdout.strip()

    first = key()
    assert first == backend.source_key()
    for name in ("compiled/small_linalg.py", "limb/ik.py"):
        with open(copy / name, "a") as f:
            f.write("\n# an edit\n")
        assert key() != first, name


# one step of eq. 6 (eq6_kernel.ik_step, whose linear algebra lives in small_linalg) on J = I: dq = dx
STEP = """
import json, os
import numpy as np
from poda_hw.compiled import backend
backend.compile_kernels()
from poda_hw.compiled import eq6_kernel
jt = np.zeros((3, 8)); jt[:, 5], jt[:, 6] = -np.inf, np.inf
w = np.zeros((8, 3))
J = np.eye(3); dq, free = np.zeros(3), np.zeros(3, dtype=np.bool_)
eq6_kernel.ik_step(3, 3, jt, J, np.zeros(3), np.array([0.1, 0.2, 0.3]), w[0], w[1], False, 1.0, 1.0, dq, free,
                   w[2], w[3], w[4], w[5], w[6], np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
cache = str(backend.cache_dir(os.environ["NUMBA_CACHE_DIR"]))
files = sorted(f for _, _, fs in os.walk(cache) for f in fs)
print(json.dumps(dict(dq=dq.tolist(), hits=sum(eq6_kernel.ik_step.stats.cache_hits.values()), cache=cache,
                      files=files)))
"""


@pytest.mark.skipif(not backend.HAVE_NUMBA, reason="numba not installed")
def test_an_edit_to_a_helper_in_another_module_recompiles_its_callers(tmp_path):
    copy = tmp_path / "poda_hw"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, PYTHONPATH=str(tmp_path), NUMBA_CACHE_DIR=str(tmp_path / "cache"))

    def run():
        done = subprocess.run([sys.executable, "-c", STEP], env=env, capture_output=True, text=True, check=True,
                              cwd=tmp_path)
        return json.loads(done.stdout.splitlines()[-1])

    fresh, cached = run(), run()
    assert fresh["dq"] == pytest.approx([0.1, 0.2, 0.3], abs=1e-15)
    assert fresh["hits"] == 0 and cached["hits"] == 1 and cached["dq"] == fresh["dq"]
    assert any(f.startswith("eq6_kernel.ik_step") and f.endswith(".nbi") for f in fresh["files"])
    # the helper, not the kernel's own file: chol_solve now doubles its answer
    linalg = copy / "compiled" / "small_linalg.py"
    source = linalg.read_text()
    edited = source.replace("        x[r] = s / L[r, r] if L[r, r] > 0.0 else 0.0\n\n\n",
                            "        x[r] = s / L[r, r] if L[r, r] > 0.0 else 0.0\n    for r in range(k):\n"
                            "        x[r] *= 2.0\n\n\n")
    assert edited != source
    linalg.write_text(edited)
    after = run()
    assert after["hits"] == 0 and after["cache"] != fresh["cache"]
    assert after["dq"] == pytest.approx([0.2, 0.4, 0.6], abs=1e-15)
