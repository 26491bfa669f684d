"""poda_hw — the PODA legged-figure animation system (Girard & Maciejewski 1985) for servo puppets.

The engine (this package) depends on numpy only. Public API:

- `load_figure(path)` → `Figure`; `Engine(figure, gait, path, speed, ...)`: `engine.step()` → `Frame`,
  `engine.run(seconds)`, `engine.command(...)` (live changes)
- `Chain.from_dh(rows, kinds="RRR", base=None)`; `chain.forward(q)`, `chain.jacobian(q)` (eq. 1–3)
- `pinv(A)` (eq. 4–5, any rank), `ik_step(chain, q, dx, centers, gains)` (eq. 6),
  `solve_ik(chain, target, q0, ...)`; `LegSolver`, `ConnectorSolver`: the compiled IK of eq. 6

The layers, what each may import and where each equation lives: docs/architecture.md.
"""

from .compiled.leg_kernels import LegSolver
from .compiled.pose_kernels import ConnectorSolver
from .figure.loader import load_figure
from .figure.model import Figure, Section
from .limb.ik import ik_step, solve_ik
from .limb.kinematics import Chain
from .limb.pseudoinverse import pinv
from .locomotion.engine import Engine, Frame

__version__ = "0.1.0"
__all__ = ["Chain", "ConnectorSolver", "Engine", "Figure", "Frame", "LegSolver", "Section", "ik_step",
           "load_figure", "pinv", "solve_ik"]
