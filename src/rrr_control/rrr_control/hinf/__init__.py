"""H∞ feedback design, one SISO controller per joint (docs/method.md §5.2). ROS-free.

After the computed-torque linearisation (docs/method.md §5.1) each joint is, from the outer-loop
acceleration w_i to the measured angle q_i, a double integrator with the loop delay and,
in joint 1, the torsional base mode. Per joint this module

1. builds the continuous design model (:func:`design_model`): 1/(s+ε)² (the poles
   shifted by ε so that the H∞ Riccati equations have no imaginary-axis poles), times a
   Padé approximation of the delay, times (joint 1) the two-mass flexibility;
2. synthesises a mixed-sensitivity H∞ controller (:func:`synthesize`): W1 on S, W2 on
   KS, W3 on T (python-control's ``augw`` structure) plus an input-disturbance channel
   of weight ``wd`` (it also bounds the plant-input sensitivity G·S; see below): γ_opt
   by bisection as the smallest γ whose slycot SB10FD central controller stabilises the
   loop (:func:`_central`; a test that is sharp on every machine), then SB10FD's central
   controller at γ = gamma_rel·γ_opt;
3. reduces it by balanced truncation (``control.balred``) to the lowest order whose
   discrete frequency response stays within ``reduce_tol`` of the full one (the errors
   of the orders tried are kept, so that tests can check the choice has margin);
4. discretises it with Tustin at Ts = 1 ms, and evaluates the DISCRETE loop
   L = P_d K_d with P_d = ZOH(1/s² · flex) · z^-2 (the two-sample delay, exact), which
   is what the margins refer to.

Why the input-disturbance channel: the plain S/KS/T problem (``control.mixsyn``, i.e.
``wd = 0``) makes the controller cancel the plant's poles at −ε with zeros, so a
constant torque error (model error, friction) is rejected with a time constant of
1/ε ≈ 100 s. Weighting G·S forbids that cancellation.

Sign convention: the measurement of ``augw``'s generalised plant is v = r − y = e and
the controller output is u = K v, so w = K e with the negative-feedback loop
L = P K, S = 1/(1 + L) — exactly what :class:`rrr_control.feedback.DiscreteSISO` runs.

The stored controllers live in ``config/hinf.yaml`` (per joint: the settings used, the
results and the discrete A, B, C, D). :func:`config.load_controllers` returns them for
``DiscreteSISO``; ``rrr-hinf-design`` (:mod:`rrr_bringup.hinf_design`) re-derives them,
and :func:`compare.compare_design` compares a re-derived design with a stored one by its
loop properties within :data:`compare.CHECK_TOLERANCES` (``--check``, the tests).

One module per role (this package: :class:`HinfError`, ``JOINTS``):

- :mod:`.model`: the design settings (:class:`~.model.Model`, :class:`~.model.Weights`,
  :func:`~.model.default_settings`), the design model, the discrete plant and its posture
  family, the weights and the generalised plant;
- :mod:`.metrics`: the discrete loop analysis (frequency grid, :func:`~.metrics.loop_metrics`,
  worst case over the family, the source's PD for comparison);
- :mod:`.synthesis`: γ bisection, central controller, reduction, Tustin
  (:func:`~.synthesis.synthesize`, :class:`~.synthesis.HinfDesign`);
- :mod:`.config`: hinf.yaml in and out (settings, controllers, results);
- :mod:`.compare`: a re-derived design against the stored one.

The MIMO check against rrr_sim's linearised arm needs both packages and lives with the
tools: :mod:`rrr_bringup.hinf_plant_check` (rrr_control does not import rrr_sim).
"""
from __future__ import annotations

JOINTS = (1, 2, 3)


class HinfError(ValueError):
    """Bad H∞ settings/config content or a failed synthesis; the message names file, joint, key."""


def _ct():
    """python-control, imported lazily (a node that only loads controllers does not need it)."""
    import control

    return control
