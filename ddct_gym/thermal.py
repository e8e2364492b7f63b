"""Clutch heat: a lumped thermal network of the dual clutch, batched over N vehicles.

Six nodes per vehicle (``NODES``), temperatures in degrees C:

- ``interface_cl1``, ``interface_cl2``: the friction interface of each clutch on its pressure
  plate's side, the facing's surface layer and the plate's skin (fast: seconds);
- ``plate_cl1``, ``plate_cl2``: each clutch's pressure plate, cast iron (slow: minutes);
- ``centre_plate``: the centre plate both clutch discs grip (one part shared by both clutches);
- ``air``: the air in the bell-housing, which loses heat to the ambient through the housing.

Clutch k's friction heat is generated at its disc's two faces, one against its pressure plate
(entering ``interface_clk``) and one against the centre plate (entering ``centre_plate``), a
share ``interface_heat_share`` to the first. Linear conductances connect interface to pressure
plate, interface to centre plate (through the disc's two facings), each plate to the air, and
the air to the ambient. ``ThermalParams`` gives every value with its source or derivation.

The step is backward Euler of the linear network, two small products per control
step: ``C (T' - T) = dt (-L T' - g (T' - T_amb)) + Q`` with ``L`` the conductance Laplacian,
whose columns sum to zero, so that summed over the nodes the stored heat changes by exactly the
heat in ``Q`` minus the loss ``dt g (T' - T_amb)`` the step itself computes (to rounding, and
stable at any step). docs/physics.md, Clutch heat, has the network, the calibration and what is
not modelled yet.

    python -m ddct_gym.thermal   # the network's time constants and the emulated launches
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ddct_gym.params import real_number

NODES = ("interface_cl1", "plate_cl1", "interface_cl2", "plate_cl2", "centre_plate", "air")
INTERFACE = (0, 2)  # node of each clutch's interface
INTERFACE_COLUMNS = slice(0, 3, 2)  # ... as a slice: a view, not a copy
PLATE = (1, 3)  # ... of each clutch's pressure plate
CENTRE, AIR = 4, 5
N_NODES = len(NODES)
TEMPERATURE_RANGE_C = (-40.0, 400.0)  # start temperatures a reset may set

# A DDCT clutch facing: outer and inner radius (m), chosen so that the uniform-pressure friction
# radius (2/3)(r_o^3 - r_i^3)/(r_o^2 - r_i^2) is 0.097 m, DDCTParams' CL1.
_FACE_OUTER_M, _FACE_INNER_M = 0.117, 0.075
FACE_AREA_M2 = math.pi * (_FACE_OUTER_M ** 2 - _FACE_INNER_M ** 2)  # 0.0253 m^2
LINING_CONDUCTIVITY_W_PER_M_K = 0.652  # new organic facing (Appl. Sci. 2019, 9(20):4287, Table A2)
LINING_HEAT_CAPACITY_J_PER_KG_K = 542.0  # the same table
LINING_DENSITY_KG_PER_M3 = 2000.0  # assumed: organic dry facings, 1.8-2.2 g/cm^3
LINING_THICKNESS_M = 0.0035  # assumed: one facing, 3.5 mm
CAST_IRON_HEAT_CAPACITY_J_PER_KG_K = 480.0  # grey cast iron, 460-500 J/(kg K)


@dataclass(frozen=True)
class ThermalParams:
    """The thermal network's parameters (SI units, temperatures in degrees C).

    Heat capacities (J/K):

    - ``interface_heat_capacity_j_per_k`` = 20: the layer that heats within one engagement. Heat
      penetrates a facing by ``sqrt(alpha t)``, ``alpha = k / (rho c)`` = 0.652 / (2000 x 542)
      = 6.0e-7 m^2/s (new lining: c = 542 J/(kg K), k = 0.652 W/(m K), Appl. Sci. 2019,
      9(20):4287, Table A2; worn: 614 J/(kg K), 0.353 W/(m K); density 2000 kg/m^3 assumed),
      0.8 mm over a shift's ~1 s of slip; a 0.8 mm layer over the face (0.0253 m^2, radii 0.075
      and 0.117 m for DDCTParams' 0.097 m friction radius) holds 0.0253 x 0.0008 x 2000 x 542 =
      22 J/K. Calibrated to 20 J/K with ``interface_plate_w_per_k`` (docs/physics.md, Clutch
      heat, Calibration): a standard-suite engagement under the paper controller then raises the
      interface by 25-40 C, the hottest standard shift stays below the fade onset, a launch on
      12 % stays below 250 C and ten in a row pass it.
    - ``plate_heat_capacity_j_per_k`` = 960: a 2.0 kg cast iron pressure plate at 480 J/(kg K)
      (cast iron 460-500 J/(kg K); a 2-4 kg plate holds 1-2 kJ/K).
    - ``centre_plate_heat_capacity_j_per_k`` = 1680: the 3.5 kg cast iron centre plate, the
      heaviest part of a dry dual clutch, since it takes a face of either clutch's heat.
    - ``air_heat_capacity_j_per_k`` = 11: 10 l of bell-housing air at 1.06 kg/m^3 (60 C) and
      1007 J/(kg K). The bell-housing air is a state of the 7-state clutch temperature model a
      TCU runs (SAE 2015-01-1144); small, so it follows the plates within seconds.

    Conductances (W/K):

    - ``interface_plate_w_per_k`` = 30: interface into its pressure plate, a conductance from
      the fast time constant. Clutch temperature models fitted to test-rig and vehicle data
      (Myklebust and Eriksson, Linkoeping, 2012-2015) have two time constants: a fast one of the
      friction surface (seconds and below) and a slow one of the bulk (minutes). The interface
      node holds the plate's skin, which heat crosses in ``d^2 / alpha``: cast iron's
      ``alpha = k / (rho c)`` = 50 / (7200 x 480) = 1.45e-5 m^2/s (grey iron, k = 50 W/(m K) and
      7200 kg/m^3 assumed) takes a 3 mm skin in 0.62 s, and ``C / tau - interface_centre`` =
      20 / 0.62 - 2.36 = 30 W/K. A launch slips for seconds, longer than this, a shift for a
      fraction of a second: the interface sheds more of a launch's heat while it slips.
    - ``interface_centre_w_per_k`` = 2.36: interface through the disc's two 3.5 mm facings to
      the centre plate, ``k A / (2 t)`` = 0.652 x 0.0253 / 0.007.
    - ``plate_air_w_per_k`` = 2.0: a pressure plate's back face and rim (0.1 m^2) to the air at
      20 W/(m^2 K), forced convection of a plate spinning at 1000-3000 rpm in the closed
      bell-housing, whose air turns with it (assumed: the low end of 20-40 W/(m^2 K)).
    - ``centre_air_w_per_k`` = 3.0: the centre plate's rim and vents (0.075 m^2) at 40 W/(m^2 K);
      its faces are covered by the discs.
    - ``air_ambient_w_per_k`` = 6.0: the bell-housing wall (0.4 m^2, inside and outside film in
      series, 15 W/(m^2 K) overall) to the ambient.

    With these the fastest modes (the interfaces) have time constants of 0.6 s and the slowest
    (the plates cooling through the air) one of about 19 minutes (``time_constants``,
    ``bulk_cooling_time_constant``).

    Partition and temperatures:

    - ``interface_heat_share`` = 0.5: the share of clutch k's friction heat entering its
      interface node; the rest enters the centre plate. The disc's two faces carry the same
      normal force, slip and friction coefficient at nearly the same radius, so they generate
      the same heat.
    - ``ambient_c`` = 25: the air around the bell-housing.
    - ``start_c`` = 70: every node at reset: a warmed-up car, whose gearbox and bell-housing run
      at 70-90 C in traffic (the low end: from it the hottest standard-suite shift peaks at
      248 C, below the fade onset). The network is not at rest there (the plates cool toward 25 C at
      minutes' time constants, a few hundred J over a 2 s shift, counted in ``heat_lost``): the
      engine's heat into the bell-housing, which holds it warm, is not modelled.

    Every value must be finite; capacities and conductances > 0, the share in [0, 1], the
    temperatures within ``TEMPERATURE_RANGE_C``. ``ValueError`` names the field otherwise.
    """

    interface_heat_capacity_j_per_k: float = 20.0
    plate_heat_capacity_j_per_k: float = 2.0 * CAST_IRON_HEAT_CAPACITY_J_PER_KG_K
    centre_plate_heat_capacity_j_per_k: float = 3.5 * CAST_IRON_HEAT_CAPACITY_J_PER_KG_K
    air_heat_capacity_j_per_k: float = 11.0
    interface_plate_w_per_k: float = 30.0
    interface_centre_w_per_k: float = round(LINING_CONDUCTIVITY_W_PER_M_K * FACE_AREA_M2
                                            / (2.0 * LINING_THICKNESS_M), 2)
    plate_air_w_per_k: float = 2.0
    centre_air_w_per_k: float = 3.0
    air_ambient_w_per_k: float = 6.0
    interface_heat_share: float = 0.5
    ambient_c: float = 25.0
    start_c: float = 70.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = real_number(getattr(self, f.name), f"ThermalParams.{f.name}")
            if f.name.endswith(("_j_per_k", "_w_per_k")) and not value > 0:
                raise ValueError(f"ThermalParams.{f.name} must be > 0, got {value!r}")
            object.__setattr__(self, f.name, value)
        if not 0.0 <= self.interface_heat_share <= 1.0:
            raise ValueError(f"ThermalParams.interface_heat_share must be in [0, 1], got {self.interface_heat_share!r}")
        for name in ("ambient_c", "start_c"):
            check_temperature(getattr(self, name), f"ThermalParams.{name}")

    def heat_capacities(self) -> np.ndarray:
        """Heat capacity of each node (``NODES``), J/K."""
        c = np.empty(N_NODES)
        c[list(INTERFACE)] = self.interface_heat_capacity_j_per_k
        c[list(PLATE)] = self.plate_heat_capacity_j_per_k
        c[CENTRE] = self.centre_plate_heat_capacity_j_per_k
        c[AIR] = self.air_heat_capacity_j_per_k
        return c

    def conductances(self) -> np.ndarray:
        """The symmetric (6, 6) matrix of conductances between nodes, W/K (zero diagonal)."""
        g = np.zeros((N_NODES, N_NODES))
        links = [(i, p, self.interface_plate_w_per_k) for i, p in zip(INTERFACE, PLATE, strict=True)]
        links += [(i, CENTRE, self.interface_centre_w_per_k) for i in INTERFACE]
        links += [(p, AIR, self.plate_air_w_per_k) for p in PLATE]
        links.append((CENTRE, AIR, self.centre_air_w_per_k))
        for a, b, value in links:
            g[a, b] = g[b, a] = value
        return g

    def ambient_conductances(self) -> np.ndarray:
        """Conductance of each node to the ambient, W/K (only the air has one)."""
        g = np.zeros(N_NODES)
        g[AIR] = self.air_ambient_w_per_k
        return g

    def system_matrix(self) -> np.ndarray:
        """``L + diag(g)``, W/K: the Laplacian of the conductances plus the ambient ones, so that
        the node heat flows are ``-(L + diag(g)) T + g T_amb``."""
        g = self.conductances()
        return np.diag(g.sum(axis=1) + self.ambient_conductances()) - g

    def time_constants(self) -> np.ndarray:
        """The network's time constants (s), fastest first: ``-1 / eigenvalue`` of
        ``-C^-1 (L + diag(g))`` (computed on its symmetric form)."""
        s = 1.0 / np.sqrt(self.heat_capacities())
        rates = np.linalg.eigvalsh(s[:, None] * self.system_matrix() * s[None, :])
        return np.sort(1.0 / rates)


def check_temperature(value: object, name: str) -> float:
    """``value`` as a float temperature in ``TEMPERATURE_RANGE_C``, else ``ValueError`` naming ``name``."""
    t = real_number(value, name)
    lo, hi = TEMPERATURE_RANGE_C
    if not lo <= t <= hi:
        raise ValueError(f"{name} must be a temperature within {lo:g}..{hi:g} C, got {value!r}")
    return t


def start_temperatures(params: ThermalParams, clutch_c: np.ndarray) -> np.ndarray:
    """Node temperatures (M, 6) at reset from each clutch's start temperature (M, 2), C: both
    nodes of clutch k at its temperature, the centre plate (which both discs grip) at their
    mean, the bell-housing air at ``params.start_c``."""
    clutch_c = np.asarray(clutch_c, dtype=float)
    t = np.empty((clutch_c.shape[0], N_NODES))
    t[:, list(INTERFACE)] = clutch_c
    t[:, list(PLATE)] = clutch_c
    t[:, CENTRE] = 0.5 * (clutch_c[:, 0] + clutch_c[:, 1])
    t[:, AIR] = params.start_c
    return t


def cooled(params: ThermalParams, temps_c: np.ndarray, seconds: float, dt: float = 0.1) -> np.ndarray:
    """Node temperatures (N, 6), C, after ``seconds`` without friction heat from ``temps_c``
    (the pause between two launches of an abuse test): backward Euler steps of ``dt`` s."""
    m = StepMatrices.of(params, dt)
    temps = np.asarray(temps_c, dtype=float).reshape(-1, N_NODES)
    for _ in range(round(seconds / dt)):
        temps = thermal_step(m, temps, np.zeros((temps.shape[0], 2)))[0]
    return temps


def heat_split(params: ThermalParams) -> np.ndarray:
    """The (2, 6) matrix that maps each clutch's friction work (N, 2), J, to node heat (N, 6):
    the interface share to each clutch's interface, the rest of both to the centre plate."""
    split = np.zeros((2, N_NODES))
    for k, node in enumerate(INTERFACE):
        split[k, node] = params.interface_heat_share
        split[k, CENTRE] = 1.0 - params.interface_heat_share
    return split


@dataclass(frozen=True)
class StepMatrices:
    """Backward Euler of the network over a step of ``dt`` s, ``M T' = C/dt T + Q/dt + g T_amb``
    with ``M = C/dt + L + diag(g)``, as row-vector products: ``T' = T @ from_temps + W @ from_work
    + offset`` for per-clutch work ``W`` (N, 2) (``from_work`` holds the heat split), and the
    step's loss to the ambient ``dt g (T' - T_amb)``."""

    dt: float
    from_temps: np.ndarray  # (6, 6): diag(C/dt) M^-T
    from_work: np.ndarray  # (2, 6): split / dt M^-T
    offset: np.ndarray  # (6,): g T_amb M^-T
    ambient_g_dt: np.ndarray  # (6,), J/K: dt g
    ambient_c: float

    @classmethod
    def of(cls, params: ThermalParams, dt: float) -> StepMatrices:
        c_dt = params.heat_capacities() / dt
        g = params.ambient_conductances()
        inverse = np.linalg.inv(np.diag(c_dt) + params.system_matrix()).T
        return cls(dt, c_dt[:, None] * inverse, heat_split(params) / dt @ inverse,
                   g * params.ambient_c @ inverse, g * dt, params.ambient_c)


def thermal_step(m: StepMatrices, temps_c: np.ndarray, work_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One backward Euler step: new temperatures (N, 6), C, and each vehicle's heat lost to the
    ambient over the step (N,), J, from node temperatures ``temps_c`` and the per-clutch
    friction work of the step ``work_j`` (N, 2), J."""
    new = temps_c @ m.from_temps
    new += work_j @ m.from_work
    new += m.offset
    lost = new @ m.ambient_g_dt
    lost -= m.ambient_c * m.ambient_g_dt.sum()
    return new, lost


def estimated_work(torque_per_newton: np.ndarray, force_n: np.ndarray, slip_rad_s: np.ndarray,
                   dt: float) -> np.ndarray:
    """The friction work (N, 2), J, of a step of ``dt`` s as a control unit estimates it from
    what it knows: its nominal torque per newton of each clutch (2,), N m/N, times the applied
    forces (N, 2), N, times the measured slip speeds (N, 2), rad/s (zero for a locked clutch),
    held over the step. It drifts from the truth as the friction does from nominal."""
    work = np.abs(slip_rad_s * force_n)
    work *= torque_per_newton * dt
    return work


class ThermalNetwork:
    """The thermal states of N vehicles and their energy account since each one's reset.

    ``step(work_j)`` takes each vehicle's per-clutch friction work over the step (N, 2), J.
    ``heat_in`` is the friction heat put in, ``heat_lost`` the heat given to the ambient (both
    summed from the steps' own terms), ``heat_stored`` the sum of ``C_i (T_i - T_start_i)``.
    """

    def __init__(self, num_vehicles: int, params: ThermalParams | None = None, dt: float = 0.01) -> None:
        self.params = p = params if params is not None else ThermalParams()
        self.matrices = StepMatrices.of(p, dt)
        self.capacities = p.heat_capacities()
        n = int(num_vehicles)
        self.temps = np.full((n, N_NODES), p.start_c)
        self.start = self.temps.copy()
        self.heat_in = np.zeros(n)
        self.heat_lost = np.zeros(n)

    def reset(self, idx: np.ndarray, clutch_c: np.ndarray) -> None:
        """Start vehicles ``idx`` at clutch temperatures ``clutch_c`` (len(idx), 2), C."""
        self.reset_nodes(idx, start_temperatures(self.params, clutch_c))

    def reset_nodes(self, idx: np.ndarray, temps_c: np.ndarray) -> None:
        """Start vehicles ``idx`` at node temperatures ``temps_c`` (len(idx), 6), C."""
        self.temps[idx] = self.start[idx] = temps_c
        self.heat_in[idx] = 0.0
        self.heat_lost[idx] = 0.0

    def step(self, work_j: np.ndarray) -> None:
        """Advance one step with per-clutch friction work ``work_j`` (N, 2), J, of the step."""
        self.temps, lost = thermal_step(self.matrices, self.temps, work_j)
        self.heat_in += work_j.sum(axis=1)
        self.heat_lost += lost

    @property
    def heat_stored(self) -> np.ndarray:
        """Heat stored in the nodes since reset (N,), J."""
        return (self.temps - self.start) @ self.capacities

    @property
    def interface_c(self) -> np.ndarray:
        """Interface temperature of each clutch (N, 2), C."""
        return self.temps[:, INTERFACE_COLUMNS]

    def summary(self, i: int) -> list[float]:
        """Vehicle ``i``'s interface temperatures (C), heat stored and heat lost (J)."""
        t = self.temps[i]
        return [float(t[INTERFACE[0]]), float(t[INTERFACE[1]]), float((t - self.start[i]) @ self.capacities),
                float(self.heat_lost[i])]


# ---------------------------------------------------------------- emulated launches
# DDCTLaunch-v0's launch on 12 % at pedal 0.6 under the launch controller (the launch_abuse suite's,
# benchmarks/launch.py): 16.5 kJ; a pulse falling to zero over 2 s puts the interface within a few C
# of that suite's peaks.
LAUNCH_ENERGY_J = 16.5e3
LAUNCH_SLIP_S = 2.0
LAUNCH_PAUSE_S = 20.0
LAUNCHES = 10


def launch_power_w(t_s: np.ndarray, energy_j: float = LAUNCH_ENERGY_J, slip_s: float = LAUNCH_SLIP_S) -> np.ndarray:
    """Friction power of one emulated launch at times ``t_s`` after its start, W: the clutch
    carries a near-constant torque while its slip falls linearly to zero, so the power falls
    linearly from ``2 E / slip_s`` to zero and integrates to ``energy_j``."""
    t = np.asarray(t_s, dtype=float)
    return np.where((t >= 0) & (t < slip_s), 2.0 * energy_j / slip_s * (1.0 - t / slip_s), 0.0)


def launch_series(params: ThermalParams | None = None, count: int = LAUNCHES, energy_j: float = LAUNCH_ENERGY_J,
                  slip_s: float = LAUNCH_SLIP_S, pause_s: float = LAUNCH_PAUSE_S, dt: float = 0.01,
                  tail_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, ThermalNetwork]:
    """``count`` launches on CL1 (first gear is odd) as heat pulses, one every ``slip_s + pause_s``
    s, then ``tail_s`` s of cooling: times (steps + 1,), s, node temperatures (steps + 1, 6), C,
    and the network at the end. Each step's heat is the exact integral of ``launch_power_w``
    over it (the pulse is linear in t)."""
    period = slip_s + pause_s
    steps = round((count * period + tail_s) / dt)
    t = np.arange(steps + 1) * dt
    local = np.mod(t, period)
    started = t < count * period
    energy = np.where(started, np.minimum(local, slip_s), 0.0)
    energy = energy_j * (2.0 * energy / slip_s - (energy / slip_s) ** 2)  # integral of the pulse to t
    cumulative = np.floor(np.minimum(t, count * period) / period) * energy_j + energy
    cumulative[t >= count * period] = count * energy_j
    work = np.zeros((steps, 2))
    work[:, 0] = np.diff(cumulative)
    net = ThermalNetwork(1, params, dt)
    temps = np.empty((steps + 1, N_NODES))
    temps[0] = net.temps[0]
    for k in range(steps):
        net.step(work[k:k + 1])
        temps[k + 1] = net.temps[0]
    return t, temps, net


def launch_peaks(t_s: np.ndarray, temps_c: np.ndarray, node: int = INTERFACE[0], count: int = LAUNCHES,
                 period_s: float = LAUNCH_SLIP_S + LAUNCH_PAUSE_S) -> list[float]:
    """The peak temperature (C) of ``node`` in each launch's period of a ``launch_series``."""
    return [float(temps_c[(t_s >= k * period_s) & (t_s < (k + 1) * period_s), node].max()) for k in range(count)]


def figure(path: str, params: ThermalParams | None = None) -> None:
    """Interface and bulk temperatures over the emulated launches, as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, temps, _ = launch_series(params, tail_s=300.0)
    fig, ax = plt.subplots(figsize=(8, 4))
    for node, label in ((INTERFACE[0], "CL1 interface"), (PLATE[0], "CL1 pressure plate"),
                        (CENTRE, "centre plate"), (AIR, "bell-housing air"), (INTERFACE[1], "CL2 interface")):
        ax.plot(t, temps[:, node], label=label, lw=1.2)
    ax.axhline(250.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("temperature (C)")
    ax.set_title(f"{LAUNCHES} launches of {LAUNCH_ENERGY_J / 1e3:g} kJ on CL1, {LAUNCH_PAUSE_S:g} s apart")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bulk_cooling_time_constant(params: ThermalParams | None = None, heat_j: float = 50e3,
                               hours: float = 1.0) -> float:
    """The bulk's cooling time constant (s) as a test rig measures it: put ``heat_j`` into CL1,
    let the network cool, and fit ``log(T_plate - T_amb)`` over the last half of ``hours``."""
    p = params if params is not None else ThermalParams()
    dt = 1.0
    net = ThermalNetwork(1, p, dt)
    net.step(np.array([[heat_j, 0.0]]))
    steps = round(hours * 3600 / dt)
    plate = np.empty(steps)
    for k in range(steps):
        net.step(np.zeros((1, 2)))
        plate[k] = net.temps[0, PLATE[0]]
    half = steps // 2
    slope = np.polyfit(np.arange(half, steps) * dt, np.log(plate[half:] - p.ambient_c), 1)[0]
    return -1.0 / slope


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", metavar="PNG", help="draw the emulated launches to this file")
    args = parser.parse_args()
    p = ThermalParams()
    print("time constants (s):", " ".join(f"{tau:.3g}" for tau in p.time_constants()))
    print(f"bulk cooling time constant: {bulk_cooling_time_constant(p) / 60:.1f} min")
    t, temps, net = launch_series(p)
    print(f"{LAUNCHES} launches of {LAUNCH_ENERGY_J / 1e3:g} kJ over {LAUNCH_SLIP_S:g} s, {LAUNCH_PAUSE_S:g} s apart:")
    peaks = [launch_peaks(t, temps, node) for node in (INTERFACE[0], PLATE[0], CENTRE)]
    for k, (interface, plate, centre) in enumerate(zip(*peaks, strict=True)):
        print(f"  launch {k + 1:2d}: interface peak {interface:6.1f} C, pressure plate {plate:6.1f} C, "
              f"centre plate {centre:6.1f} C")
    balance = net.heat_in[0] - net.heat_stored[0] - net.heat_lost[0]
    print(f"heat in {net.heat_in[0]:.1f} J = stored {net.heat_stored[0]:.1f} J + lost {net.heat_lost[0]:.1f} J "
          f"(residual {balance:.2e} J)")
    if args.figure:
        figure(args.figure, p)
        print("wrote", args.figure)


if __name__ == "__main__":
    main()
