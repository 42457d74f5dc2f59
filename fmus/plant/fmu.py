"""The plant FMU ``KafPlant``: robot + leg + motors + drivers + sensors (FMI 2.0 co-simulation).

This module holds the FMU's variable table, its single source of truth. The start values of the
physical parameters are read from the plant core's defaults (``kaf_plant_default_params``), so
they are never written twice. The C side is ``src/kaf_plant_fmu.c``; it calls the same plant
core as the CLI and the tests. Variable meanings: docs/fmus.md.
"""

from __future__ import annotations

import math
from kafsim.fmus.fmu_builder import Experiment, FmuSpec, Variable
from kafsim.fmus.plant.model import MOTOR_JOINTS, JOINTS, PLANT_SOURCES, SRC_DIR, lib, plant_parameters

__all__ = ["MODEL_IDENTIFIER", "TICK_S", "ACS712", "variables", "plant_spec"]

MODEL_IDENTIFIER = "KafPlant"
#: default communication step: the firmware tick
TICK_S = 1e-3
#: current sensors (sec. 5.1: "ASC712" = Allegro ACS712): zero-current output VCC/2 at 5 V supply;
#: theta uses the 20 A part (100 mV/A, its ~6 A peak exceeds the 5 A part), phi and alpha the 5 A part
ACS712 = {"theta": (2.5, 0.100), "phi": (2.5, 0.185), "alpha": (2.5, 0.185)}
DEG = math.pi / 180.0
#: robot ROM (sec. 3) bounds the initial pose
POSE_RANGE = {"theta": (-50 * DEG, 90 * DEG), "phi": (-60 * DEG, 60 * DEG),
              "alpha": (-70 * DEG, 60 * DEG), "psi": (-50 * DEG, 50 * DEG)}
#: bound of the patient torque inputs: over 10x the largest maximal voluntary torque of docs/patient.md
#: (knee extension 2.5 N m/kg x 150 kg = 375 N m), so no real person is rejected and a unit slip (N mm) is
PATIENT_TORQUE_MAX = 5000.0
WORDS = {"theta": "knee F/E", "phi": "foot A/A", "alpha": "ankle P/D", "psi": "foot S/P"}


def variables() -> list[Variable]:
    """The plant FMU's variable table (value references follow this order within each type)."""
    d = plant_parameters(2)
    P = lambda *a, **k: Variable(*a, causality="parameter", variability="fixed", **k)  # noqa: E731
    v = [
        P("subject", "Integer", start=2, min=0, max=3,
          description="subject preset (paper sec. 4.2): 1 = 45 kg/1.5 m, 2 = 65 kg/1.7 m (Table 1), "
                      "3 = 85 kg/1.9 m; 0 = use mass and height"),
        P("mass", "Real", unit="kg", start=65.0, min=30.0, max=150.0, description="subject mass (subject = 0)"),
        P("height", "Real", unit="m", start=1.7, min=1.5, max=1.9, description="subject height (subject = 0)"),
        P("reduced_model", "Boolean", start=True,
          description="true: reduced model of sec. 4.2 (psi = psi_coupling * phi, eq. 18); "
                      "false: full 4-DOF model with the psi spring of eq. 7"),
        P("psi_coupling", "Real", unit="1", start=d.psi_coupling, min=-5.0, max=5.0,
          description="eq. 18: psi = psi_coupling * phi in the reduced model"),
        P("k_theta", "Real", unit="N.m/rad", start=d.k_theta, min=0.0, max=1e4,
          description="knee stiffness K_theta (pendulum test, sec. 4.1)"),
        P("b_theta", "Real", unit="N.m.s/rad", start=d.b_theta, min=0.0, max=1e4,
          description="knee damper (T_d of eq. 13)"),
    ]
    v += [P(f"stiffness_scale_{j}", "Real", unit="1", start=1.0, min=0.0, max=100.0,
            description=f"scale factor of the {WORDS[j]} stiffness (eqs. 5-7)") for j in JOINTS]
    v += [P("driver_drop", "Real", unit="V", start=d.driver_drop, min=0.0, max=10.0,
            description="L298 total saturation voltage (source + sink)")]
    for k, j in enumerate(MOTOR_JOINTS):
        mo = d.motor[k]
        v += [
            P(f"Kt_{j}", "Real", unit="N.m/A", start=mo.Kt, min=1e-6, max=1e3,
              description=f"{j}-motor torque (= back-EMF) constant at the gear motor output (sec. 5.1)"),
            P(f"R_{j}", "Real", unit="ohm", start=mo.R, min=1e-6, max=1e5,
              description=f"{j}-motor armature resistance (derived from the rated point, docs/model.md)"),
            P(f"L_{j}", "Real", unit="H", start=mo.L, min=1e-9, max=1e2, description=f"{j}-motor armature inductance"),
            P(f"N_{j}", "Real", unit="1", start=mo.N, min=1e-3, max=1e4,
              description=f"{j} transmission ratio (joint torque = N x gear motor torque)"),
            P(f"J_{j}", "Real", unit="kg.m2", start=mo.J, min=0.0, max=1e2,
              description=f"{j}-motor rotor + gearbox inertia at the gear motor output"),
            P(f"b_motor_{j}", "Real", unit="N.m.s/rad", start=mo.b, min=0.0, max=1e3,
              description=f"{j}-motor viscous friction at the gear motor output"),
            P(f"tau_c_{j}", "Real", unit="N.m", start=mo.tau_c, min=0.0, max=1e3,
              description=f"{j}-motor Coulomb friction at the gear motor output"),
            P(f"R_warmup_{j}", "Real", unit="s-1", start=0.0, min=-0.01, max=0.01,
              description=f"{j}-motor resistance change during the session: R(t) = R_{j} (1 + R_warmup_{j} t) "
                          "(copper +0.39 %/K warming up, docs/safety.md)"),
        ]
    for j in MOTOR_JOINTS:
        off, sens = ACS712[j]
        v += [P(f"sensor_offset_{j}", "Real", unit="V", start=off, min=0.0, max=5.0,
                description=f"{j} current sensor output at zero current (ACS712: VCC/2)"),
              P(f"sensor_sensitivity_{j}", "Real", unit="V/A", start=sens, min=1e-4, max=10.0,
                description=f"{j} current sensor sensitivity"),
              P(f"sensor_offset_drift_{j}", "Real", unit="V/s", start=0.0, min=-0.01, max=0.01,
                description=f"{j} current sensor zero drift during the session: offset + drift t "
                            "(ACS712 zero-current output slope with temperature, docs/safety.md)")]
    v += [P(f"encoder_offset_{j}", "Real", unit="rad", start=0.0, min=-0.5, max=0.5,
            description=f"{j}-encoder shaft angle at joint angle 0 (where the encoder's zero sits: homing "
                        "error, docs/safety.md)") for j in JOINTS]
    v += [P(f"{j}_start", "Real", unit="rad", start=0.0, min=POSE_RANGE[j][0], max=POSE_RANGE[j][1],
            description=f"initial {WORDS[j]} angle (psi ignored in the reduced model)") for j in JOINTS]
    v += [P("substeps", "Integer", start=1, min=1, max=256,
            description="minimum number of integrator sub-steps per communication step (the plant takes "
                        "more when a step is longer than max_substep; docs/model.md, Integration)")]
    # inputs
    v += [Variable(f"duty_{j}", "Real", "input", "continuous", unit="1", start=0.0, min=-1.0, max=1.0,
                   description=f"signed PWM duty of the {j}-motor's L298 bridge, held over the step")
          for j in MOTOR_JOINTS]
    v += [Variable("supply_voltage", "Real", "input", "continuous", unit="V", start=d.supply_voltage,
                   min=0.0, max=46.0, description="L298 supply voltage (46 V is the L298's maximum)")]
    v += [Variable(f"motor_connected_{j}", "Boolean", "input", "discrete", start=True,
                   description=f"false: the {j}-motor's leads are open (no current)") for j in MOTOR_JOINTS]
    # outputs
    O = lambda *a, **k: Variable(*a, causality="output", variability="continuous", **k)  # noqa: E731
    v += [O(j, "Real", unit="rad", description=f"{WORDS[j]} angle") for j in JOINTS]
    v += [O(f"{j}_dot", "Real", unit="rad/s", description=f"{WORDS[j]} rate") for j in JOINTS]
    v += [O(f"current_{j}", "Real", unit="A", description=f"{j}-motor armature current") for j in MOTOR_JOINTS]
    v += [O(f"voltage_{j}", "Real", unit="V",
            description=f"{j}-motor terminal voltage applied over the last step") for j in MOTOR_JOINTS]
    v += [O(f"torque_{j}", "Real", unit="N.m",
            description=f"{j}-motor output torque at the joint (after friction and transmission)")
          for j in MOTOR_JOINTS]
    v += [O("T_psi", "Real", unit="N.m",
            description="S/P torque produced by the foot (reduced model, eq. 13 T_psi); 0 in the full model")]
    v += [O(f"encoder_shaft_{j}", "Real", unit="rad",
            description=f"angle of the {j}-encoder's shaft" + (" (on the phi-motor shaft: N_phi x phi)" if j == "phi" else ""))
          for j in JOINTS]
    v += [O(f"sensor_voltage_{j}", "Real", unit="V", description=f"{j} current sensor output voltage")
          for j in MOTOR_JOINTS]
    # appended (value references of the variables above stay as they were)
    v += [P("max_substep", "Real", unit="s", start=lib().kaf_plant_default_max_substep(), min=1e-7, max=1.0,
            description="longest integrator sub-step: each communication step h is split into "
                        "max(substeps, ceil(h / max_substep)) equal sub-steps (accuracy-derived default, "
                        "error table in docs/model.md)"),
          P("integrator", "Integer", start=0, min=0, max=1,
            description="0: exponential RK4 (motor currents' R/L decay exact; the default), 1: classical RK4 "
                        "(for comparison, benchmarks/plant_integration_error.py)")]
    # appended (issue 23): the patient's torques, the port through which a model of a person acts
    v += [Variable(f"patient_torque_{j}", "Real", "input", "continuous", unit="N.m", start=0.0,
                   min=-PATIENT_TORQUE_MAX, max=PATIENT_TORQUE_MAX,
                   description=f"torque the patient applies at the {WORDS[j]} joint, in its positive direction, "
                               "held over the step and added to the generalized forces of eq. 13"
                               + (" (reduced model: through psi = psi_coupling * phi, i.e. psi_coupling x this "
                                  "on the phi equation; docs/model.md)" if j == "psi" else ""))
          for j in JOINTS]
    return v


def plant_spec() -> FmuSpec:
    """The :class:`~kafsim.fmus.fmu_builder.FmuSpec` of ``KafPlant``."""
    return FmuSpec(
        model_identifier=MODEL_IDENTIFIER,
        description="kafsim plant: 4-DOF knee and ankle-foot rehabilitation robot + human leg + DC gear "
                    "motors + L298 drivers + sensors (Alipour et al., sec. 4)",
        version="0.1.0",
        author="kafsim",
        variables=variables(),
        c_sources=[SRC_DIR / "kaf_plant_fmu.c", *PLANT_SOURCES],
        internal_header=SRC_DIR / "kaf_plant_fmu_internal.h",
        include_dirs=[SRC_DIR],
        fixed_step=None,
        default_experiment=Experiment(start=0.0, stop=60.0, step=TICK_S),
    )
