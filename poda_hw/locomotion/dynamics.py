"""PODA's simple dynamics of legged locomotion (paper, "MODELING THE DYNAMICS OF LEGGED LOCOMOTION").

The body's motion is decomposed by leg and by direction, and computed ahead of the legs (fig. 13):
translation first, then the yaw that needs to know where the body is going, then the footholds.

Vertical (eq. 12–13). Each leg i pushes with a constant upward force F_i while it supports; its
share of the weight is g/N_s (N_s legs on its section), so gravity is counted once: the body's vertical
acceleration is Σ_supporting F_i/m_s − g, exactly −g with no foot down. Leg i's contribution z_i has
acceleration a_i = F_i/m_s − g/N_s in support and −g/N_s in transfer; from its mid-stance it pushes
(support/2), falls (transfer) and restores (support/2), returning to the same height with zero
velocity at the next mid-stance when transfer = (a_i / (g/N_s)) · support (eq. 13, per leg share).
The accelerations follow from each cycle's timing; for a regular cycle F_i = m_s g / (N_s · duty),
and an animator's F_i sets the transfer through eq. 13 (`DynamicBody.timing`). Each section's height
is its standing height plus the superposition of its legs' contributions (each centred on its cycle
mean); two sections (the PODA animal's front and rear) give the body its pitch.

Horizontal (eq. 14–15). The desired velocity is the path's velocity at the body's progress along it
(with a cross-track term that steers back onto the path); the acceleration is the velocity error per
frame, its magnitude capped by Σ ‖F_max‖/m over the feet on the ground (eq. 14), in its direction
(eq. 15); none in flight. Each supporting leg adds a backward acceleration while it restores (before
mid-stance) and a forward one while it pushes (after), `surge_fraction` of its F_max/m — within the
cap.

Rotation (the paper's σ̈ equation). The desired yaw is the direction of the body's own motion (its
velocity, known ahead). At each leg's mid-stance it commits to its share 1/N of the change between
the yaw there and the desired yaw one period later: σ̈ = Δσ / (push · (push + fall)), applied
positively while it pushes, not during its fall, negatively while it restores, so that its part of
the turn is done, at rest, at its next mid-stance — also in runs, where the feet leave the ground.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from ..compiled import body_kernels as bk
from ..errors import PodaError
from ..figure.model import Dynamics, Figure
from .body import CHUNK, BodyModel, FrameStore
from .gait import Gait
from .path import BodyPath
from .schedule import Schedule


class DynamicBody(BodyModel):
    """Body poses under PODA's dynamics: `pose(k)` (4, 4) of the root section for any frame k ≥ −∞
    (frames before 0: at rest at the start), `poses(k0, n)` (n, 4, 4) for a block.

    `legs_section` (L,) the section index of each leg; `section_mass` (S,) kg; `sections_in_root` each
    section's pose in the root's frame at the centre pose (the second gives the pitch).

    The recursions run in compiled blocks (`body_kernels`) and their per-frame states are kept
    (`FrameStore`): translation first, ahead of the yaw, whose commits look up the desired yaw a cycle
    later; then the poses, with the sections' heights vectorised over the block's times. `backend`
    ("numba", "numpy", None: numba when available) chooses those kernels (`body_kernels.kernels`).
    """

    def __init__(self, path: BodyPath, schedule: Schedule, dt_s: float, height_m: float, dyn: Dynamics,
                 legs_section: np.ndarray, section_mass: np.ndarray, sections_in_root: list[np.ndarray],
                 backend: str | None = None):
        self.path, self.schedule, self.dt, self.height = path, schedule, dt_s, height_m
        self.kernels = bk.kernels(backend)               # "numba", "numpy" or None (body_kernels.kernels)
        self.g = dyn.gravity_mps2
        self.legs_section = np.asarray(legs_section, dtype=np.int64)
        L = len(self.legs_section)
        S = len(section_mass)
        self.n_on = np.array([max(1, int(np.sum(self.legs_section == s))) for s in range(S)])
        self._section_kg = np.asarray(section_mass, float)       # the figure's sections' masses
        self._horizontal(dyn)
        self.sections_in_root = sections_in_root
        off = sections_in_root[1][:3, 3] if len(sections_in_root) > 1 else np.zeros(3)
        self._rear = np.array([np.hypot(off[0], off[1]), 1.0 if off[0] < 0 else -1.0])   # for the pitch
        self._vertical_tables()
        # horizontal: per frame the state before its step; _tstate the state at the store's top
        self._trans = FrameStore(0, p=(2,), v=(2,), s=(), h=())
        yaw0 = float(path.heading(0.0))
        self._tstate = np.r_[np.asarray(path.position(0.0), float), 0.0, 0.0, 0.0, yaw0]
        # yaw: per frame the state after its commits; _ys (yaw, omega, last desired yaw) at the top
        self._yaws = FrameStore(0, yaw=(), omega=(), last=(), alpha=(L,), committed=(L,))
        self._ys = np.array([yaw0, 0.0, yaw0])
        self._alpha_legs = np.zeros(L)                             # current push angular accel per leg
        self._committed = np.full(L, -np.inf)                      # mid-stance time of each leg's last commit
        self._poses = FrameStore(0, T=(4, 4))
        self._before: dict[int, np.ndarray] = {}                   # poses of frames before 0

    def _horizontal(self, dyn: Dynamics) -> None:
        """The mass (whole body: horizontal; per section: vertical), the legs' force limits (N) and
        the horizontal recursion's parameters (eq. 14–15) of `dyn` (its gravity this model's)."""
        section_kg = self._section_kg
        total = float(dyn.mass_kg if dyn.mass_kg is not None else np.sum(section_kg))
        share = section_kg / max(float(np.sum(section_kg)), 1e-12)
        self.dyn = dyn
        self.mass = total                                          # whole body (horizontal)
        self.section_mass = total * share                          # per section (vertical)
        weight_share = self.section_mass[self.legs_section] * self.g / self.n_on[self.legs_section]  # (L,) N
        L = len(self.legs_section)
        f_max = np.full(L, dyn.max_force_n) if dyn.max_force_n is not None else dyn.max_force_of_weight * weight_share
        self.f_max = np.ascontiguousarray(f_max, dtype=float)
        self._prm = np.array([self.dt, self.mass, dyn.path_gain_per_s, dyn.surge_fraction], dtype=float)

    def set_forces(self, k: int, dyn: Dynamics) -> None:
        """From frame k on, `dyn`'s mass, the legs' force limits, surge and path gain (eq. 14–15): the
        state at frame k is kept — the body's position, velocity, yaw and turn rate — and the
        recursions computed again from there, so the motion is continuous and only its acceleration
        answers to the new limits. The vertical model (eq. 12–13) is not changed: `dyn`'s gravity
        must be this model's (a new gravity would move the bounce already under way)."""
        if dyn.gravity_mps2 != self.g:
            raise PodaError(f"dynamics: gravity {dyn.gravity_mps2:g} m/s² is not the walking body's {self.g:g}")
        self.rewind(k)
        self._horizontal(dyn)

    @classmethod
    def for_walk(cls, figure: Figure, dynamics: Dynamics, path: BodyPath, schedule: Schedule, dt_s: float,
                 height_m: float) -> DynamicBody:
        """The dynamics of `figure` walking `path` on `schedule`: its sections' masses and centre poses."""
        names = [s.name for s in figure.sections]
        in_root = figure.section_poses(figure.reference_q)
        return cls(path, schedule, dt_s, height_m, dynamics, np.array([names.index(c.parent) for c in figure.legs]),
                   np.array([s.mass_kg for s in figure.sections]), [in_root[n] for n in names])

    @staticmethod
    def timing(gait: Gait, figure: Figure, dynamics: Dynamics) -> Gait:
        """With the animator's vertical leg force F, eq. 13 fixes the transfer: a leg's net upward
        acceleration in support, a = F/m_s − g/N_s, must carry the body through its fall, so
        transfer = (a / (g/N_s)) · support. The support (eq. 7) and speed are kept; the period follows."""
        F = dynamics.vertical_force_n
        if F is None:
            return gait
        sections, legs = figure.sections, figure.legs
        names = [s.name for s in sections]
        total = dynamics.mass_kg if dynamics.mass_kg is not None else sum(s.mass_kg for s in sections)
        share = [s.mass_kg / sum(x.mass_kg for x in sections) for s in sections]
        sec = names.index(legs[0].parent)
        n_on = sum(1 for c in legs if c.parent == legs[0].parent)
        m_s, gs = total * share[sec], dynamics.gravity_mps2 / n_on
        a = F / m_s - gs                                                   # eq. 12, this leg's share
        if a <= 0:
            raise PodaError(f"--vertical-force {F:g} N cannot lift the body: each of the {n_on} legs on "
                            f"section {names[sec]} must push more than its share of the weight, "
                            f"{m_s * gs:.3g} N (eq. 12)")
        return gait.with_(support_s=gait.support_s, transfer_s=a / gs * gait.support_s)

    # -- vertical: closed form per leg and cycle ----------------------------------------------
    def _vertical_tables(self) -> None:
        self.share_g = np.ascontiguousarray(self.g / self.n_on[self.legs_section], dtype=float)  # (L,) g / N_s
        # each leg's contribution is centred on its mean over a cycle of the starting gait, so the
        # body moves about its standing height (a fixed offset: no jump when the gait changes)
        g0 = self.schedule.gait0
        self._mean = self._cycle_means(g0)
        # vertical regimes: (t0, t1, regular schedule, means, or None, None: level, each leg's share of
        # gravity); a gait change (or a new gravity) cross-fades to the next
        self._regimes: list[tuple[float, float, Schedule | None, np.ndarray | None, np.ndarray]] = [
            (-np.inf, -np.inf, Schedule(g0, backend=self.kernels.name), self._mean, self.share_g)]

    def _cycle_means(self, g: Gait, share_g: np.ndarray | None = None) -> np.ndarray:
        """(L,) each leg's mean contribution over a regular cycle of gait g (trapezoid, 2001 samples),
        under each leg's share of gravity `share_g` (L,) (None: this model's)."""
        share_g = self.share_g if share_g is None else share_g
        L = len(share_g)
        tau = np.linspace(0.0, g.period_s, 2001)
        cyc = np.tile([0.0, 0.5 * g.support_s, 0.5 * g.support_s + g.transfer_s, g.period_s], (L, 1, 1))
        z = np.empty((len(tau), L))                  # each leg on its own "section"
        self.kernels.vertical(cyc, np.ones(L, np.int64), tau, share_g, np.zeros(L), np.arange(L), z)
        return np.asarray(np.trapezoid(z, tau, axis=0) / g.period_s)

    def shift_vertical(self, gait: Gait | None, anchor: float, t0: float, t1: float) -> None:
        """A gait change: over [t0, t1] the body's height cross-fades (smoothstep) from the superposition
        before to `gait`'s (each leg's regular ballistic contribution in the new rhythm at `anchor`), or,
        for None, to the standing height — the engine levels the body while the legs shift phase
        (their contributions would not cancel, and a regular rhythm's bounce would not match their
        steps), and fades the new gait's in once they are in step."""
        if gait is None:
            self._regimes.append((t0, t1, None, None, self.share_g))
        else:
            self._regimes.append((t0, t1, Schedule(gait, anchor, self.kernels.name), self._cycle_means(gait),
                                  self.share_g))

    def set_gravity(self, k: int, dyn: Dynamics, t0: float, t1: float) -> None:
        """A new gravity (`dyn`'s, with its other parameters: `set_forces`) from frame k: over [t0, t1] s
        the body's height cross-fades (smoothstep) from the bounce under way to the same rhythm's under
        the new gravity — each leg's ballistic contribution scales with its share g/N_s (eq. 12–13) —
        as a gait change's does. The rhythm must be a steady one (no cross-fade under way at t0)."""
        last = self._regimes[-1]
        sched = last[2]
        if sched is None or last[1] > t0:
            raise PodaError("dynamics: a new gravity is not taken while the bounce cross-fades (a gait change "
                            "under way); send it again once it is over")
        self.g = dyn.gravity_mps2
        self.share_g = np.ascontiguousarray(self.g / self.n_on[self.legs_section], dtype=float)
        self._regimes.append((t0, t1, sched, self._cycle_means(sched.gait0), self.share_g))
        self.rewind(k)
        self._horizontal(dyn)

    def section_heights(self, t_s: np.ndarray | float) -> np.ndarray:
        """(S,) each section's height offset from standing (m) at time t, or (n, S) for times t (n,):
        the superposition of its legs' ballistic contributions (eq. 12–13: from rest at mid-stance a
        leg pushes, falls at −g/N and restores, back to rest at its next mid-stance; for the cycles in
        which a leg changes gait both accelerations are re-chosen so that it still returns), cross-faded
        (smoothstep) across gait changes."""
        t = np.asarray(t_s, dtype=float)
        flat = np.ascontiguousarray(t.reshape(-1))
        (_, _, sched0, mean0, share0), *later = self._regimes
        out = self._superposition(sched0, mean0, share0, flat)
        for t0, t1, sched, mean, share_g in later:
            z = self._superposition(sched, mean, share_g, flat)
            x = (flat - t0) / (t1 - t0)
            w = (x * x * (3.0 - 2.0 * x))[:, None]
            fade = ((flat > t0) & (flat < t1))[:, None]
            out = np.where((flat >= t1)[:, None], z, np.where(fade, (1.0 - w) * out + w * z, out))
        return out[0] if t.ndim == 0 else out.reshape(t.shape + (out.shape[-1],))

    def _superposition(self, sched: Schedule | None, mean: np.ndarray | None, share_g: np.ndarray,
                       times: np.ndarray) -> np.ndarray:
        """(n, S) the sections' heights at times (n,) of the regular rhythm `sched` (None: level, zeros),
        each leg's share of gravity `share_g` (L,)."""
        if sched is None or mean is None:
            return np.zeros((len(times), len(self.section_mass)))
        out = np.empty((len(times), len(self.section_mass)))
        cyc, cnt = sched.cycles_window(float(times.min()), float(times.max()))
        self.kernels.vertical(cyc, cnt, times, share_g, mean, self.legs_section, out)
        return out

    # -- horizontal (eq. 14–15) ---------------------------------------------------------------
    def _ensure_translation(self, k_end: int) -> None:
        """Compute the horizontal recursion up to frame k_end - 1 (in blocks of at least CHUNK).

        Per frame: the desired velocity is the path's at the body's progress plus the cross-track
        term; the acceleration is the velocity error per frame, capped by Σ F_max/m over the feet on
        the ground (eq. 14) in its direction (eq. 15), plus each supporting leg's surge (backward
        while it restores, forward while it pushes), within the cap; none in flight. The surge acts
        along the body's direction of motion (the last frame's that moved, at first the path's). Near
        an open path's end the desired speed is at most what half the legs' force limit can brake
        from in the distance left, so the body stops at the end; standing there, no surge."""
        top = self._trans.top
        if k_end <= top:
            return
        n = max(k_end - top, CHUNK)
        tb = self.path.tables()
        if tb[0][4] == 0:
            self.path.speed(0.0)                 # raises: the path has no speed
        times = (top + np.arange(n)) * self.dt
        push = np.empty((n, len(self.f_max)), dtype=bool)
        sup = self.schedule.support_block(times, push_out=push)
        rows = self._trans.append(n)
        self.kernels.translate(*tb, self._tstate, sup, push, self.f_max, self._prm,
                               rows["p"], rows["v"], rows["s"], rows["h"])

    def progress_m(self, k: int) -> float:
        """The body's progress along the path (m) at frame k (0 before the start)."""
        if k < 0:
            return 0.0
        self._ensure_translation(k + 1)
        return float(self._trans.row("s", k))

    def _progress_rows(self, k0: int, k1: int) -> np.ndarray:
        self._ensure_translation(k1)
        return self._trans.rows("s", k0, k1)

    def velocity(self, k: int) -> np.ndarray:
        """(2,) body velocity at frame k (m/s)."""
        if k < 0:
            return np.zeros(2)
        self._ensure_translation(k + 1)
        return self._trans.row("v", k).copy()

    # -- yaw ----------------------------------------------------------------------------------
    def _ensure_yaw(self, k_end: int) -> None:
        """Compute the yaw recursion up to frame k_end - 1 (the paper's σ̈ equation).

        The desired yaw is the direction of the body's own motion. At each leg's mid-stance it commits
        its 1/N share of the change between the yaw there and the desired yaw one cycle later, plus
        its share of the error now: σ̈ = Δσ / (push · (push/2 + fall + restore/2)) — the paper's
        σ̈ = Δσ / (push · (push + fall)) when push and restore are equal — applied positively while it
        pushes, not during its fall, negatively while it restores, so that its part of the turn is
        done, at rest, at its next mid-stance. Over a frame the angular acceleration is the exact
        time-average of every leg's piecewise-constant profile. A body moving against its facing
        (braking, settling at an open path's end) steps back without turning round: the desired yaw
        holds."""
        top = self._yaws.top
        if k_end <= top:
            return
        n = max(k_end - top, CHUNK)
        cyc, cnt = self.schedule.cycles_window(top * self.dt, (top + n) * self.dt)
        t_end = (top + n) * self.dt + 1e-9
        reach = np.where(cyc[:, :, 0] <= t_end, cyc[:, :, 3], -np.inf).max()
        self._ensure_translation(int(np.ceil(reach / self.dt)) + 2)
        vel = self._trans.rows("v", self._trans.base, self._trans.top)
        # a mid-stance before the model's first frame commits nothing: at the start the figure stood
        # (frames before 0 are at rest), after a stop (`resumed`; a gait change made while starting
        # may have moved it) the stance turned the body until then and its velocity there is not this
        # model's. Committed, a cycle whose push was before the first frame would integrate only its
        # restore: a lasting yaw-rate deficit, −α·push, and on a circle a steady lag behind the
        # velocity's heading (the PODA walk: 8.9°, servo_quadruped's walk 2.3°)
        first = self._trans.base * self.dt
        for i in range(len(self._committed)):
            t_mid = self.schedule.cycle_at(i, top * self.dt).t_mid
            if t_mid < first - 1e-9:
                self._committed[i] = max(self._committed[i], t_mid)
        rows = self._yaws.append(n)
        self.kernels.yaw(cyc, cnt, vel, self._trans.base, top, float(self.dt), self._ys, self._alpha_legs,
                         self._committed, rows["yaw"], rows["omega"], rows["alpha"], rows["committed"],
                         rows["last"])

    def yaw(self, k: int) -> float:
        if k < 0:
            return float(self.path.heading(0.0))
        self._ensure_yaw(k + 1)
        return float(self._yaws.row("yaw", k))

    # -- poses --------------------------------------------------------------------------------
    def _assemble(self, p, yaw, times) -> np.ndarray:
        """(n, 4, 4) root poses at positions p (n, 2), yaws (n,) and times (n,): the root section's
        height, and the pitch from the sections' heights (front root, rear second: the rear section,
        behind the root, rises by L·sin(pitch) when the body pitches nose-down)."""
        z = self.section_heights(times)
        out = np.empty((len(times), 4, 4))
        self.kernels.body_poses(np.ascontiguousarray(p), np.ascontiguousarray(yaw, dtype=float), z,
                                float(self.height), self._rear, out)
        return out

    def _new_poses(self, top: int, n: int) -> np.ndarray:
        self._ensure_yaw(top + n)
        z = self.section_heights((top + np.arange(n)) * self.dt)
        out = np.empty((n, 4, 4))
        self.kernels.body_poses(self._trans.rows("p", top, top + n), self._yaws.rows("yaw", top, top + n), z,
                                float(self.height), self._rear, out)
        return out

    def _pose_at_negative(self, k: int) -> np.ndarray:
        return self._poses_at_negative(np.array([k]))[0]

    def _poses_at_negative(self, ks: np.ndarray) -> np.ndarray:
        p = np.asarray(self.path.position(0.0), float)        # at rest at the start, stepping in place
        n = len(ks)
        return self._assemble(np.tile(p, (n, 1)), np.full(n, self.yaw(-1)), np.asarray(ks) * self.dt)

    def forget_before(self, k: int) -> None:
        for store in (self._poses, self._yaws, self._trans):
            store.drop_before(min(int(k), store.top))
        for j in [j for j in self._before if j < k]:
            del self._before[j]
        self.schedule.forget_before(k * self.dt - 1.0)
        for _, _, sched, _, _ in self._regimes:
            if sched is not None:
                sched.forget_before(k * self.dt - 1.0)
        while len(self._regimes) > 1 and self._regimes[1][1] < k * self.dt - 1.0:
            self._regimes.pop(0)          # a finished cross-fade: the older regime is no longer used

    def restart(self, k: int, path: BodyPath, s_m: float = 0.0) -> None:
        """From frame k on follow `path`, on which the body's progress at frame k is `s_m` (a live
        change of path: 0, it starts where the body is): the state at frame k is kept."""
        self.rewind(k)
        self.path = path
        self._tstate[4] = s_m                   # (p, v, s, h): the state at the store's top, frame k

    def rewind(self, k: int) -> None:
        """Forget every prediction from frame k on (a live change): they are computed again. Frames
        already forgotten (`forget_before`) cannot be recomputed: k is at least the first one kept."""
        tr, ya = self._trans, self._yaws
        k = max(int(k), tr.base, ya.base, self._poses.base)
        if tr.base <= k < tr.top:
            self._tstate[:] = np.r_[tr.row("p", k), tr.row("v", k), tr.row("s", k), tr.row("h", k)]
            tr.truncate(k)
        if ya.base <= k < ya.top:
            self._ys[:] = (ya.row("yaw", k), ya.row("omega", k), ya.row("last", k))
            self._alpha_legs[:] = ya.row("alpha", k)
            self._committed[:] = ya.row("committed", k)
            ya.truncate(k)
        self._poses.truncate(k)
        for j in [j for j in self._before if j >= k]:
            del self._before[j]

    # -- after a stop (poda_hw.locomotion.stance) ---------------------------------------------
    def compose(self, p: np.ndarray, yaw: np.ndarray, heights: np.ndarray) -> np.ndarray:
        """(n, 4, 4) root poses at positions p (n, 2), yaws (n,) and section heights (n, S) given."""
        out = np.empty((len(yaw), 4, 4))
        self.kernels.body_poses(np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(yaw, dtype=float),
                                np.ascontiguousarray(heights, dtype=float), float(self.height), self._rear, out)
        return out

    def resumed(self, k: int, path: BodyPath, p: np.ndarray, v: np.ndarray, yaw: float, omega: float, s_m: float,
                committed: np.ndarray) -> DynamicBody:
        """A copy walking `path` again from frame k, the body at p (2,) with velocity v (2,) m/s, facing
        yaw turning at omega rad/s, s_m along the path: its recursions start again from that state in
        stores of its own from frame k; committed (L,) each leg's last mid-stance (no turn commits
        before its next one). The vertical regimes are shared (the bounce keeps its rhythm: a gait
        change reaches both). This model is left as it was: it still answers the frames before the
        stop (a connector's bend looks back to its chunk's start)."""
        L = len(self.f_max)
        new = copy.copy(self)
        new.path, new._before = path, {}
        new._trans = FrameStore(k, p=(2,), v=(2,), s=(), h=())
        heading = math.atan2(v[1], v[0]) if np.hypot(*v) > 1e-6 else float(yaw)
        new._tstate = np.r_[np.asarray(p, float), np.asarray(v, float), float(s_m), heading]
        new._yaws = FrameStore(k, yaw=(), omega=(), last=(), alpha=(L,), committed=(L,))
        new._ys = np.array([float(yaw), float(omega), float(yaw)])
        new._alpha_legs = np.zeros(L)
        new._committed = np.asarray(committed, dtype=float).copy()
        new._poses = FrameStore(k, T=(4, 4))
        return new
