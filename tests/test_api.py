"""The package's public API: `poda_hw.__all__` names what `from poda_hw import *` gives, each documented,
and `poda_hw.Engine(poda_hw.load_figure(name))` walks (the API the design promises)."""

import poda_hw


def test_every_name_in_all_exists_and_has_a_docstring():
    assert len(set(poda_hw.__all__)) == len(poda_hw.__all__)
    for name in poda_hw.__all__:
        assert hasattr(poda_hw, name), name
        doc = getattr(poda_hw, name).__doc__
        assert doc and doc.strip(), f"poda_hw.{name} has no docstring"


def test_the_engine_is_exported():
    assert "Engine" in poda_hw.__all__


def test_star_import_gives_exactly_all():
    namespace: dict = {}
    exec("from poda_hw import *", namespace)
    assert set(namespace) - {"__builtins__"} == set(poda_hw.__all__)


def test_the_engine_steps_a_shipped_figure():
    fig = poda_hw.load_figure("biped")
    frame = poda_hw.Engine(fig).step()
    assert isinstance(frame, poda_hw.Frame)
    assert frame.q.shape == (fig.n_joints,) and frame.index == 0
