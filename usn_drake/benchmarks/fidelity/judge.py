"""Drake as the judge: the simulated BH8-282 closed on one object at the planner's palm poses,
what it touches and where its fingers stop, then the hold test."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh

from usn_drake.benchmarks.fidelity.hand_scene import HandSim, build_hand_scene
from usn_drake.benchmarks.fidelity.hold import hold_test
from usn_drake.benchmarks.fidelity.settings import (
    CONTACT_FORCE_MIN,
    FIRST_TOUCH_EVERY,
    HOLD_LOADS,
    OBJECT_MOTIONS,
    RELEASE_SETTLE,
    check_hold_loads,
    check_object_modulus,
)
from usn_drake.grasping.hand_model import FINGERS


@dataclass
class DrakeClosure:
    joints: np.ndarray                 # 6: prox1, dist1, prox2, dist2, prox3, dist3 (rad)
    touching: dict[str, bool]          # HAND_PARTS -> touching after closing
    force: dict[str, float]            # HAND_PARTS -> contact force (N)
    initial_touching: list[str]        # parts in contact after the first step (the open hand at X_WP)
    pushed: float                      # m: the object's centre of mass moved while closing
    X_WO: np.ndarray                   # 4 x 4: the object's pose after closing (it started at identity)
    held: bool | None                  # None when the hold test did not run
    hold_shift: dict[str, float] = field(default_factory=dict)   # direction -> largest shift (m)
    failed_direction: str | None = None
    first_touch: np.ndarray | None = None   # 6: each finger's angles when one of its links first touched (NaN: never)
    released_shift: float = 0.0        # m: ``still`` only: how far the freed object settled before the hold test
    touching_settled: dict[str, bool] | None = None   # ``still`` only: HAND_PARTS touching once it settled
    # load (g) -> held in all six directions; a larger load is tried only once the smaller one held
    held_by_load: dict[float, bool] = field(default_factory=dict)
    sim_time: float = 0.0
    wall_time: float = 0.0

    @property
    def max_load_held(self) -> float:
        """The largest load (g) held in all six directions (0 when the first one was not)."""
        return max((g for g, ok in self.held_by_load.items() if ok), default=0.0)


def _hold_settings():
    """The station's plant config, Barrett driver and trial timing, from the default scenario."""
    from usn_drake.scene.schema import BarrettDriver
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    scenario = load_scenario(SCENARIO_DIR / "default.yaml")
    driver = next(d for d in scenario.model_drivers.values() if isinstance(d, BarrettDriver))
    return scenario.plant_config, driver, scenario.trial


class DrakeHandJudge:
    """Closes the simulated BH8-282 on one object at given palm poses."""

    def __init__(self, name: str, mesh: trimesh.Trimesh, hold: bool = True, object_motion: str = "free",
                 object_modulus: float | None = None, hold_loads: tuple[float, ...] = HOLD_LOADS):
        """``object_motion`` (``OBJECT_MOTIONS``): ``free``, the fingers may push the object while
        they close; ``still``, its floating joint is locked while they close and unlocked for the
        hold test (the planner's static-object assumption, so the closure's geometry is judged
        apart from the object's motion); ``welded``, welded where it is, no hold test.
        ``object_modulus``: the object's hydroelastic modulus (Pa; default: the station's).
        ``hold_loads``: the hold test's loads in g, increasing; each from the closed state."""
        from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS, ObjectModelOptions, build_object_model
        from usn_drake.data.ycb_masses import published_mass

        if object_motion not in OBJECT_MOTIONS:
            raise ValueError(f"object_motion must be one of {', '.join(OBJECT_MOTIONS)}, not {object_motion!r}")
        self.name, self.mesh, self.object_motion = name, mesh, object_motion
        self.hold_loads = check_hold_loads(hold_loads)
        self.hold = hold and object_motion != "welded"
        self.object_modulus = float(OBJECT_HYDROELASTIC_MODULUS if object_modulus is None else object_modulus)
        check_object_modulus(self.object_modulus)
        self.model = build_object_model(name, mesh, ObjectModelOptions(mass=published_mass(name),
                                                                     hydroelastic_modulus=self.object_modulus))
        self.plant_config, self.driver, self.trial = _hold_settings()

    def close(self, X_WP: np.ndarray, spread: float) -> DrakeClosure:
        """The hand closed at palm pose ``X_WP`` with ``spread``: its angles, touches and the
        object's motion, then (when this judge holds) the hold test at each load in turn."""
        t0 = time.perf_counter()
        scene = build_hand_scene(self.plant_config, self.driver, self.trial, self.model.sdf_path, self.object_motion,
                                 np.asarray(X_WP, float), float(spread))
        sim = HandSim(scene, lock_object=self.object_motion == "still")
        start = sim.com_W()
        # A discrete plant's contact results come from its steps: the first one shows what the
        # open hand at X_WP already touches (or lies inside).
        sim.advance_to(scene.plant.time_step())
        initial = [p for p, f in sim.contacts().items() if f > CONTACT_FORCE_MIN]
        first_touch, t_closed = self._close_fingers(sim)
        force = sim.contacts()
        out = DrakeClosure(sim.angles(), {p: f > CONTACT_FORCE_MIN for p, f in force.items()}, force, initial,
                           float(np.linalg.norm(sim.com_W() - start)), sim.object_pose(), None,
                           first_touch=first_touch)
        if self.object_motion == "still" and self.hold:
            t_closed = self._release(sim, out, start, t_closed)
        held_at = sim.com_W()
        sim_time = t_closed
        if self.hold and any(out.touching.values()):
            sim_time = self._hold_tests(sim, out, t_closed, held_at, sim_time)
        elif self.hold:
            out.held = False
            out.failed_direction = "no contact"
        out.sim_time, out.wall_time = sim_time, time.perf_counter() - t0
        return out

    def _close_fingers(self, sim: HandSim) -> tuple[np.ndarray, float]:
        """Close in short steps through the trial's close and settle time, noting each finger's
        angles when one of its links first touches (NaN: never). Returns them and the time closed."""
        first_touch = np.full(6, np.nan)
        t_closed = self.trial.close_duration + self.trial.settle_duration
        t = 0.0
        while t < t_closed - 1e-9:
            t = min(t + FIRST_TOUCH_EVERY, t_closed)
            sim.advance_to(t)
            touching = sim.contacts()
            q = sim.angles()
            for i, f in enumerate(FINGERS):
                if np.isnan(first_touch[2 * i]) and max(touching[f"f{f}_proximal"],
                                                        touching[f"f{f}_distal"]) > CONTACT_FORCE_MIN:
                    first_touch[2 * i:2 * i + 2] = q[2 * i:2 * i + 2]
        return first_touch, t_closed

    @staticmethod
    def _release(sim: HandSim, out: DrakeClosure, start: np.ndarray, t_closed: float) -> float:
        """Free a ``still`` object and let it settle in the grip (the locked joint took whatever the
        squeezed compliant contact pushed), noting how far it went and what then touches; the hold
        test starts from there. Returns the time it has settled by."""
        sim.unlock_object()
        t_closed += RELEASE_SETTLE
        sim.advance_to(t_closed)
        out.released_shift = float(np.linalg.norm(sim.com_W() - start))
        out.touching_settled = sim.touching()
        return t_closed

    def _hold_tests(self, sim: HandSim, out: DrakeClosure, t_closed: float, held_at: np.ndarray,
                    sim_time: float) -> float:
        """The hold test at each load in turn from the closed state, up to the first not held, into
        ``out`` (``held`` and its direction and shifts are the first load's). Returns ``sim_time``
        plus the time each test simulated."""
        closed = sim.snapshot()
        for g in self.hold_loads:
            held, failed, shifts, t_used = hold_test(sim, closed, t_closed, held_at, g)
            sim_time += t_used
            out.held_by_load[g] = held
            if g == self.hold_loads[0]:
                out.held, out.failed_direction, out.hold_shift = held, failed, shifts
            if not held:
                break
        return sim_time
