"""Robot backends by name, as python-can chooses bus interfaces: the loop's robot and its
dashboard come from the layers above the core through entry points, so the core names none of them.

    hound-deploy --hw sim            the backend registered as ``sim`` (sim2sim: the simulated HOUND
                                     in a process of its own, answering on a CAN link)
    hound-deploy --hw can0[,...]     the backend registered as ``can`` (hw: CAN channels, motor drivers)

Entry-point groups (``pyproject.toml``): ``hound_toolkit.robots`` (name → a ``RobotBackend``
class) and ``hound_toolkit.dashboards`` (``live`` → the live dashboard's start function).
A backend ``prepare``s from the command line's options without touching a bus (bad input raises a
``HoundInputError``), then ``open``s the robot when the loop starts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable

from hound_deploy.child import START_TIMEOUT_S
from hound_deploy.errors import HoundInputError
from hound_deploy.interface import RobotInterface

ROBOT_GROUP = "hound_toolkit.robots"
DASHBOARD_GROUP = "hound_toolkit.dashboards"
SIM = "sim"
CAN = "can"


@dataclass(frozen=True)
class RobotOptions:
    """What the user asked for: ``channels`` (None: the simulated robot), the python-can
    ``interface``, the hardware config file, faults to inject [(t s, spec)] (simulation only), and
    ``start_timeout`` [s]: the longest wait for a helper process or for the drivers' first answers;
    for the simulated robot only, ``sim_params`` (an actuator params file it plays),
    ``sim_fixed_base`` (its trunk held in the air, as a robot hung up on a stand) and
    ``sim_stance`` (the mode whose nominal stance it starts in: the policy's, a biped upright)."""

    channels: tuple[str, ...] | None
    interface: str | None = None
    config_path: str | None = None
    sim_faults: tuple[tuple[float, str], ...] = ()
    start_timeout: float = START_TIMEOUT_S
    sim_params: str | None = None
    sim_fixed_base: bool = False
    sim_stance: str = "quadruped"

    def simulation_only(self) -> list[str]:
        """The options given that only a simulated robot takes, as their flags."""
        return [flag for flag, given in (("--sim-fault", self.sim_faults), ("--sim-params", self.sim_params),
                                         ("--sim-fixed-base", self.sim_fixed_base)) if given]


@dataclass
class OpenedRobot:
    """A running robot: the loop's ``robot``; ``truth`` (simulation: the simulator's state for the
    report); ``processes`` (pids the loop's CPU is kept free of); ``apply_fault`` (simulation)."""

    robot: RobotInterface
    truth: Callable[[], dict] | None = None
    processes: tuple[int, ...] = ()
    apply_fault: Callable[[str], None] | None = None
    close: Callable[[], None] = field(default=lambda: None)


class RobotBackend(ABC):
    """How one kind of robot is set up. ``config`` (after ``prepare``): its hardware config, with
    ``interface`` and ``transmission`` (what the bundle's training contract is checked against);
    ``simulated`` (after ``prepare``): the other end is a simulated robot, so the loop may run in
    slow motion (``hound_deploy.timebase``)."""

    config: Any
    simulated: bool = False

    @abstractmethod
    def prepare(self, options: RobotOptions) -> None:
        """Validate ``options`` and load the config; nothing is started. HoundInputError if bad."""

    @abstractmethod
    def open(self, can_log: str | None = None) -> OpenedRobot:
        """Start the robot (and whatever it needs); ``can_log``: a candump .log of every frame."""


def robot_backend(hw: str) -> RobotBackend:
    """The backend for ``--hw``: ``sim`` or, for channel names, ``can``."""
    name = SIM if hw == SIM else CAN
    found = {ep.name: ep for ep in entry_points(group=ROBOT_GROUP)}
    if name not in found:
        raise HoundInputError(f"no robot backend {name!r} is installed (have: {', '.join(sorted(found)) or 'none'}); "
                              "reinstall the toolkit: pip install -e .")
    return found[name].load()()


def dashboard_starter() -> Callable | None:
    """The live dashboard's start function, or None when no dashboard is installed."""
    found = {ep.name: ep for ep in entry_points(group=DASHBOARD_GROUP)}
    return found["live"].load() if "live" in found else None
