"""The gait clock of the paper (section III-B), vectorised over a batch of environments.

Per leg i (LEG_NAMES order RH, LH, RF, LF):

- gait cycle function  g_i(t) = sin(2π u_i), u_i = w((t/T + φ_i) mod 1): the leg's phase ψ warped
  (``leg_phase``) so that the stance half u ∈ [0, ½) lasts the share s = T_st/T of the cycle and the
  swing half the rest; s = ½ (every gait below the speed heuristic) is the paper's plain sine;
- contact constraint   f_i = g_i if the foot is in contact else −g_i  (f_i ∈ [−1, 1]);
  the barrier asks f_i ≥ d (d = ``gait_bound`` < 0): stance where g_i ≥ −d, swing where g_i ≤ d;
- foot clearance       l_i = p_i − (max H_sample,i + p_des) where swing is enforced (g_i ≤ d),
  else 0; the barrier asks l_i ≥ ``clearance_bound``;
- stand mode (‖command‖ < 0.2): cyclic inputs zero, every foot asked to be in contact;
- speed heuristic (rotary gallop, biped) above 1.75 m/s: T_st = L / v_x, T = T_st + T_sw,
  s = T_st / T; the gallop's φ = [0, 0.4 T_st/T, 0.5 + 0.4 T_st/T, 0.5] (continuous with the
  preset at 1.75 m/s, where T_st = T_sw = 0.36 s, T = 0.72 s and s = ½);
- tripod (LF lifted in the paper's experiment): for the lifted leg f = −1 in contact, +1 in the air, and l always the first case;
- biped: the gait and clearance constraints apply to the two stance legs only (``active`` mask).

The clock integrates a phase p ∈ [0, 1) (p += dt / T) so that a period that changes with the
command stays continuous; with a constant period p = t/T mod 1 exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.robot import LEG_NAMES

STAND_COMMAND_NORM = 0.2
"""Commands with ‖(v_x, v_y, ω_z)‖ below this put the clock in stand mode (paper)."""


@dataclass(frozen=True)
class GaitSpec:
    """One gait: period [s], phase offsets per leg (RH, LH, RF, LF), constraint bounds."""

    name: str
    period: float
    offsets: tuple[float, float, float, float]
    gait_bound: float = -0.6
    clearance_bound: float = -0.08
    foot_height_target: float = 0.15
    """p_des [m]: desired swing-foot height above the highest terrain sample around the foot."""
    lifted_leg: str | None = None
    """Tripod: the leg kept in the air."""
    stance_legs: tuple[str, ...] | None = None
    """Biped: the two legs whose gait/clearance constraints apply (others unconstrained)."""
    stand_mode: bool = True
    """Whether small commands switch to stand mode (disabled for biped, as in the paper)."""
    gallop_speed_threshold: float | None = None
    """Above this forward command [m/s] the stance-time heuristic sets T_st = L / v_x (rotary
    gallop, biped; the paper's heuristic from galloping, hence the name)."""
    stride_length: float = 0.63
    """L [m] of the heuristic."""
    swing_time: float = 0.36
    """T_sw [s] of the heuristic, fixed at every speed."""
    fixed_offsets: bool = False
    """The heuristic keeps φ (biped); False: the rotary gallop's φ(T_st/T) of the paper."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0):
            raise HoundInputError(f"gait {self.name!r}: period must be a positive number of seconds, got {self.period}")
        if len(self.offsets) != len(LEG_NAMES) or not all(math.isfinite(o) for o in self.offsets):
            raise HoundInputError(f"gait {self.name!r}: offsets must be 4 finite numbers (RH, LH, RF, LF)")
        h = self.gallop_speed_threshold
        if h is not None and not (math.isfinite(h) and h > 0 and self.stride_length > 0 and self.swing_time > 0
                                  and math.isclose(self.stride_length / h + self.swing_time, self.period,
                                                   rel_tol=1e-6)):
            raise HoundInputError(f"gait {self.name!r}: the speed heuristic must meet the period at its threshold "
                                  f"(L / v + T_sw = T: {self.stride_length} / {h} + {self.swing_time} != {self.period})")
        if not -1.0 < self.gait_bound <= 0.0:
            raise HoundInputError(f"gait {self.name!r}: gait_bound must be in (-1, 0], got {self.gait_bound}")
        for leg in ((self.lifted_leg,) if self.lifted_leg else ()) + (self.stance_legs or ()):
            if leg not in LEG_NAMES:
                raise HoundInputError(f"gait {self.name!r}: unknown leg {leg!r}; legs are {LEG_NAMES}")

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["offsets"] = list(self.offsets)
        d["stance_legs"] = list(self.stance_legs) if self.stance_legs else None
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GaitSpec":
        d = dict(d)
        d["offsets"] = tuple(d["offsets"])
        if d.get("stance_legs") is not None:
            d["stance_legs"] = tuple(d["stance_legs"])
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise HoundInputError(f"unknown gait fields {sorted(unknown)}")
        return cls(**d)


TROT = GaitSpec("trot", 0.72, (0.0, 0.5, 0.5, 0.0))
"""Trot: diagonal pairs RH+LF and LH+RF in anti-phase. The paper writes φ = (0, 0.5, 0, 0.5) for
its order (RH, LH, RF, LF) while calling the pairs diagonal; those offsets would pair the two right
legs (a pace), so the diagonal pairing is taken as the intent."""
PRESETS: dict[str, GaitSpec] = {
    "trot": TROT,
    "transverse_gallop": GaitSpec("transverse_gallop", 0.82, (0.0, 0.2, 0.5, 0.7)),
    "rotary_gallop": GaitSpec("rotary_gallop", 0.72, (0.0, 0.2, 0.7, 0.5), gait_bound=-0.3,
                              gallop_speed_threshold=1.75),
    "tripod": replace(TROT, name="tripod", lifted_leg="LF"),
    "biped": replace(TROT, name="biped", stance_legs=("RH", "LH"), stand_mode=False, gallop_speed_threshold=1.75,
                     fixed_offsets=True),
}
"""The paper's gaits. Tripod: a trot with LF held up (the paper's experiment; ``lifted_leg`` picks
another). Biped: the hind legs' trot with the gallop's stance-time heuristic for speed."""


def leg_phase(phase: np.ndarray, offsets: np.ndarray, stance_fraction: np.ndarray | float = 0.5) -> np.ndarray:
    """Each leg's position u_i ∈ [0, 1) on its cycle (n, 4): ψ = (p + φ_i) mod 1 mapped piecewise
    linearly so that ψ ∈ [0, s) → u ∈ [0, ½) (the stance half, g ≥ 0) and ψ ∈ [s, 1) → [½, 1).

    phase (n,); offsets (n, 4) or (4,); stance_fraction s (n,) or scalar in (0, 1); s = ½ is u = ψ.
    """
    psi = np.mod(np.asarray(phase)[..., None] + offsets, 1.0)
    s = np.asarray(stance_fraction, dtype=float)[..., None]
    return np.where(psi < s, 0.5 * psi / s, 0.5 + 0.5 * (psi - s) / (1.0 - s))


def gait_cycle(phase: np.ndarray, offsets: np.ndarray, stance_fraction: np.ndarray | float = 0.5) -> np.ndarray:
    """g_i = sin(2π u_i) (n, 4), u_i from ``leg_phase``; with s = ½ the paper's sin(2π(p + φ_i))."""
    return np.sin(2.0 * np.pi * leg_phase(phase, offsets, stance_fraction))


def stance_remaining(phase: np.ndarray, offsets: np.ndarray, stance_fraction: np.ndarray | float = 0.5) -> np.ndarray:
    """Share of each leg's clock stance (g ≥ 0) still to come (n, 4): 1 at its start, 0 in swing."""
    return np.maximum(1.0 - 2.0 * leg_phase(phase, offsets, stance_fraction), 0.0)


def clock_stance_remaining(phase: float, offsets, stance_fraction: float) -> list[float]:
    """``stance_remaining`` of one clock in Python floats (4 legs: the estimator's every tick):
    1 − ψ_i/s in stance (ψ_i < s, where 1 − 2u_i is that to the bit), 0 in swing."""
    s = float(stance_fraction)
    psi = [(float(phase) + o) % 1.0 for o in offsets]
    return [1.0 - x / s if x < s else 0.0 for x in psi]


def effective_cycle(g: np.ndarray, stand: np.ndarray) -> np.ndarray:
    """g_i (n, 4) with stand mode applied: 1 (stance asked of every foot) where ``stand`` (n,) is set."""
    return np.where(np.asarray(stand, dtype=bool)[..., None], 1.0, g)


def enforced_phases(g_eff: np.ndarray, gait_bound: float) -> tuple[np.ndarray, np.ndarray]:
    """(stance, swing) (n, 4) bool: where the clock enforces stance (g ≥ −d) and swing (g ≤ d),
    d = ``gait_bound`` ≤ 0; between them is the flexible margin. ``g_eff`` from ``effective_cycle``."""
    return g_eff >= -gait_bound, g_eff <= gait_bound


def stance_time_range(period: float, bound: float, stance_fraction: float = 0.5) -> tuple[float, float]:
    """Desirable stance-time range [s] for f_i ≥ bound (bound = d ≤ 0) with period T and the clock's
    stance share s (T_st = sT, T_sw = (1 − s)T).

    Stance is forced where g ≥ −d, i.e. u ∈ [a, ½ − a] with a = asin(−d)/(2π), which lasts
    (1 − 4a)·T_st; swing is forced for (1 − 4a)·T_sw. So a stance may last from (1 − 4a)·T_st to
    T − (1 − 4a)·T_sw; with s = ½ that is [(½ − 2a)T, (½ + 2a)T].
    """
    if not -1.0 < bound <= 0.0:
        raise HoundInputError(f"bound must be in (-1, 0], got {bound}")
    if not 0.0 < stance_fraction < 1.0:
        raise HoundInputError(f"stance_fraction must be in (0, 1), got {stance_fraction}")
    core = 1.0 - 4.0 * math.asin(-bound) / (2.0 * math.pi)
    return core * stance_fraction * period, period - core * (1.0 - stance_fraction) * period


def desirable_stance_range(spec: GaitSpec, command: np.ndarray) -> tuple[float, float]:
    """``stance_time_range`` [s] of ``spec``'s clock at one command (3,) = (v_x, v_y, ω_z)."""
    period, _, share = GaitClock(spec).timing(np.asarray(command, dtype=float).reshape(1, 3))
    return stance_time_range(float(period[0]), spec.gait_bound, float(share[0]))


BOUNCE_S = 0.03
"""[s] a swing gap shorter than this is a foot bouncing at touchdown, not a lift-off."""


def debounce_contact(c: np.ndarray, t: np.ndarray, min_gap: float) -> np.ndarray:
    """One leg's contact (n,) bool with swing gaps shorter than ``min_gap`` [s] filled (a foot
    bouncing at touchdown is one stance); t (n,) [s]."""
    c = c.copy()
    edges = np.diff(c.astype(int))
    ups = np.flatnonzero(edges == -1) + 1  # first swing sample
    downs = np.flatnonzero(edges == 1) + 1  # first stance sample
    for u in ups:
        nxt = downs[downs > u]
        if len(nxt) and t[nxt[0]] - t[u] < min_gap:
            c[u:nxt[0]] = True
    return c


def stance_durations(contact: np.ndarray, t: np.ndarray, min_gap: float = BOUNCE_S) -> list[np.ndarray]:
    """Per leg, the durations [s] of complete stance phases (touchdown to lift-off); swing gaps
    under ``min_gap`` s are bounces, not lift-offs."""
    out = []
    for leg in range(contact.shape[1]):
        c = debounce_contact(contact[:, leg], t, min_gap).astype(int)
        edges = np.diff(c)
        down = np.flatnonzero(edges == 1) + 1
        up = np.flatnonzero(edges == -1) + 1
        up = up[up > (down[0] if len(down) else len(c))]
        k = min(len(down), len(up))
        out.append(t[up[:k]] - t[down[:k]])
    return out


def percent_of_range(stance_time: float | np.ndarray, time_range: tuple[float, float]) -> float | np.ndarray:
    """Where a measured stance time falls in a desirable range, in percent (0 = lower bound)."""
    lo, hi = time_range
    return 100.0 * (np.asarray(stance_time) - lo) / (hi - lo)


@dataclass
class GaitState:
    """The clock's outputs for a batch of n environments at one instant."""

    phase: np.ndarray  # (n,) in [0, 1)
    g: np.ndarray  # (n, 4) gait cycle values; −1 for a leg the gait keeps in the air (``GaitClock.held_up``)
    stand: np.ndarray  # (n,) bool, stand mode
    period: np.ndarray  # (n,) [s]
    offsets: np.ndarray  # (n, 4)
    stance_fraction: np.ndarray  # (n,) s = T_st / T of ``leg_phase``

    @property
    def stance_time(self) -> np.ndarray:
        """The clock's stance time T_st (n,) [s]."""
        return self.stance_fraction * self.period

    @property
    def cyclic(self) -> np.ndarray:
        """Observation inputs (n, 2): sin, cos of 2π·phase, zero in stand mode."""
        out = np.stack([np.sin(2 * np.pi * self.phase), np.cos(2 * np.pi * self.phase)], axis=-1)
        out[self.stand] = 0.0
        return out


@dataclass
class GaitClock:
    """Batched gait clock: ``step(dt, command)`` advances it, ``constraints(...)`` scores feet."""

    spec: GaitSpec
    num_envs: int = 1
    phase: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.phase = np.zeros(self.num_envs)
        self._lifted = np.array([leg == self.spec.lifted_leg for leg in LEG_NAMES])
        stance = self.spec.stance_legs
        self.active = np.array([stance is None or leg in stance for leg in LEG_NAMES])
        """(4,) bool: legs whose gait/clearance constraints apply."""
        self.held_up = self._lifted | ~self.active
        """(4,) bool: legs the gait keeps off the ground (the tripod's lifted leg, the biped's front
        legs): their g is −1 at every phase, so whatever reads the clock (the estimator's contact
        prior, the dashboard, the schedule measures) expects them in the air."""

    def reset(self, env_ids: np.ndarray | slice = slice(None), phase: float | np.ndarray = 0.0) -> None:
        self.phase[env_ids] = phase

    def timing(self, command: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Period (n,) [s], offsets (n, 4) and stance share s (n,) for commands (n, 3) = (v_x, v_y, ω_z)."""
        command = np.asarray(command, dtype=float)
        n = len(command)
        spec = self.spec
        period = np.full(n, spec.period)
        offsets = np.broadcast_to(np.asarray(spec.offsets), (n, 4)).copy()
        share = np.full(n, 0.5)
        if spec.gallop_speed_threshold is not None:
            fast = command[:, 0] > spec.gallop_speed_threshold
            if fast.any():
                t_st = spec.stride_length / command[fast, 0]
                t = t_st + spec.swing_time
                period[fast], share[fast] = t, t_st / t
                if not spec.fixed_offsets:
                    r = 0.4 * t_st / t
                    offsets[fast] = np.stack([np.zeros_like(r), r, 0.5 + r, np.full_like(r, 0.5)], axis=-1)
        return period, offsets, share

    def state(self, command: np.ndarray) -> GaitState:
        """The clock's outputs at the current phase for commands (n, 3)."""
        command = np.asarray(command, dtype=float).reshape(self.num_envs, 3)
        return self._state(command, *self.timing(command))

    def step(self, dt: float, command: np.ndarray) -> GaitState:
        """Advance the phase by dt [s] at the command's period; return the new state."""
        command = np.asarray(command, dtype=float).reshape(self.num_envs, 3)
        period, offsets, share = self.timing(command)
        self.phase = np.mod(self.phase + dt / period, 1.0)
        return self._state(command, period, offsets, share)

    def _state(self, command: np.ndarray, period: np.ndarray, offsets: np.ndarray, share: np.ndarray) -> GaitState:
        stand = np.zeros(self.num_envs, dtype=bool)
        if self.spec.stand_mode:
            stand = np.linalg.norm(command, axis=-1) < STAND_COMMAND_NORM
        g = np.where(self.held_up, -1.0, gait_cycle(self.phase, offsets, share))
        return GaitState(self.phase.copy(), g, stand, period, offsets, share)

    def constraints(self, state: GaitState, contact: np.ndarray, foot_height: np.ndarray,
                    terrain_max: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Gait constraint f (n, 4) and foot clearance l (n, 4) [m] (paper eqs. 3, 4).

        contact (n, 4) bool; foot_height (n, 4) [m] world z of the foot's lowest point;
        terrain_max: highest terrain sample within 5 cm of each foot (n, 4) or scalar [m].
        Inactive legs (biped) get f = 1, l = 0 (never penalised); use ``active`` to mask them.
        """
        spec = self.spec
        contact = np.asarray(contact, dtype=bool)
        g_eff = effective_cycle(state.g, state.stand)  # stand mode: every foot asked to be in contact
        f = np.where(contact, g_eff, -g_eff)
        swing = enforced_phases(g_eff, spec.gait_bound)[1] | self._lifted  # the tripod's leg stays up
        l = np.where(swing, foot_height - (terrain_max + spec.foot_height_target), 0.0)
        f = np.where(self._lifted, np.where(contact, -1.0, 1.0), f)
        f = np.where(self.active, f, 1.0)
        l = np.where(self.active, l, 0.0)
        return f, l
