"""A tension-controlled winch: it reels a tether to bring its tension to the command.

Between the commanded tension and an elastic tether sits a winch, which can only pay the
line out or reel it in. Its outer loop turns a tension error into a reel-rate command,
its inner loop follows that command as a motor does, and both have limits:

- rate command ``v_c = clip((l0 / l) l' + g (e + s / t_I), -v_max, v_max)`` with the
  tension error ``e = T - T_c`` and its integral ``s``: pay out as the line leaves the
  winch (``l`` and ``l'``, the measured length of the line at the winch and its rate;
  at ``(l0 / l) l'`` the strain holds), plus more while the line is tauter than
  commanded. The gain
  ``g = l0 / (kappa t_T)`` is scheduled on the unstretched length ``l0`` so that the
  tension follows the command with the time constant ``t_T`` at any length (``T ~ kappa
  (l - l0) / l0``, so ``T' ~ -(kappa / l0) g e``). A stiff line turns any lag of the reel
  rate into a tension error that a proportional loop would keep (the motor lags the line
  speed while the ends accelerate), so the integral, with its time ``t_I``, removes it.
  While the rate command is at its limit the integral is drawn back towards it
  (back-calculation, ``s' = e + (t_I / (g t_T)) (v_c - v_wanted)``), so that it does not
  wind up; the correction is continuous, which a stiff integrator needs (an integration
  switched off at the limit chatters on it);
- reel acceleration ``a = clip((v_c - v) / t_v + a_ff, -a_max, a_max)``: the motor follows
  the rate command with the time constant ``t_v``, within its acceleration limit, and
  with the rate of the pay-out that holds the strain, ``a_ff = d/dt ((l0 / l) l')``, fed
  forward while the command is within its limit: otherwise the motor lags the line speed
  as the ends accelerate, by ``t_v l''``, and a stiff line turns that lag into a tension
  error of ``kappa t_v l'' / l0`` for the integral to chase.

The winch's states are its paid-out (unstretched) length ``l0``, its reel rate ``v``
(``l0' = v``) and the error integral ``s``. Units are those of :mod:`.spatial`: lengths
in ``L``, time ``tau = w t``, tensions in ``m w^2 L``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import casadi as ca

# The order of :meth:`WinchLimits.vector`.
WINCH_PARAMETERS = ('tension_time', 'integral_time', 'speed_time', 'max_rate',
                    'max_acceleration')


@dataclass(frozen=True)
class WinchLimits:
    """A winch's loop time constants and limits (nondimensional).

    Attributes
    ----------
    tension_time : float
        Time constant of the tension loop ``t_T`` (tau, > 0).
    integral_time : float
        Integral time of the tension loop ``t_I`` (tau, > 0).
    speed_time : float
        Time constant of the motor's rate loop ``t_v`` (tau, > 0).
    max_rate : float
        Largest reel rate (L per unit tau, > 0).
    max_acceleration : float
        Largest reel acceleration (L per unit tau squared, > 0).
    """

    tension_time: float
    integral_time: float
    speed_time: float
    max_rate: float
    max_acceleration: float

    def __post_init__(self) -> None:
        for name in WINCH_PARAMETERS:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'winch {name}: expected a finite value > 0, got {value}')

    def vector(self) -> list[float]:
        """Return the limits in the order of :data:`WINCH_PARAMETERS`."""
        return [float(getattr(self, name)) for name in WINCH_PARAMETERS]


def winch_rates(tension_command: ca.SX, tension: ca.SX, line: ca.SX, line_rate: ca.SX,
                line_acceleration: ca.SX, rest: ca.SX,
                rate: ca.SX, integral: ca.SX, stiffness: ca.SX,
                limits: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Return ``(l0', v', s')``: the winch's states' rates, symbolically.

    Parameters
    ----------
    tension_command, tension : casadi.SX
        The commanded tension and the line's tension at the winch.
    line, line_rate, line_acceleration : casadi.SX
        The length of the line at the winch (for a massless line, the distance between
        its ends; for a chain, its first segment) and its first two derivatives.
    rest, rate, integral : casadi.SX
        The winch's states: unstretched length paid out, reel rate, error integral.
    stiffness : casadi.SX
        The line's ``kappa`` (the gain's schedule).
    limits : casadi.SX
        The values of :meth:`WinchLimits.vector`.
    """
    tension_time, integral_time, speed_time, max_rate, max_acceleration = (
        limits[i] for i in range(len(WINCH_PARAMETERS)))
    gain = rest / (stiffness * tension_time)
    error = tension - tension_command
    holding = rest / line * line_rate  # the pay-out rate that holds the strain
    wanted = holding + gain * (error + integral / integral_time)
    command = ca.fmin(ca.fmax(wanted, -max_rate), max_rate)
    holding_rate = (rate * line_rate + rest * line_acceleration) / line \
        - rest * line_rate ** 2 / line ** 2
    feedforward = ca.if_else(ca.fabs(wanted) < max_rate, holding_rate, 0.0)
    acceleration = ca.fmin(ca.fmax((command - rate) / speed_time + feedforward,
                                   -max_acceleration), max_acceleration)
    winding = error + integral_time / (gain * tension_time) * (command - wanted)
    return rate, acceleration, winding
