"""Walking truth: a kinematically exact walk of the two leg pairs on flat ground (issue 4).

Not a dynamic simulation: the motion is prescribed by smooth curves, and every other quantity
follows from the foot geometry of :mod:`ranger_est.model.feet` by closed-form kinematics. All
angles, hip positions and their first and second derivatives are evaluated in second-order Taylor
arithmetic (:class:`Jet`), so rates and accelerations are the exact derivatives of the angles and
positions, to rounding.

The step cycle (step ``k`` starts when foot ``N_k`` touches down at ``t_k``)
--------------------------------------------------------------------------------
* **Touchdown.** The swing foot meets the ground tangentially: in the last part of the swing its
  lowest possible point descends as a C2 smoothstep to zero height while the ankle extends to its
  landing angle, so the foot arrives with zero relative velocity and acceleration (a soft
  landing; dynamic consistency is not the aim). It lands on its arc, or, selectably, on its heel
  corner (the case of Appendix C-4).
* **Double stance** ``[t_k, t_k + T_ds)``: both feet on the ground, their attitudes linear in
  time; a foot on its arc rolls without slipping, a foot on its heel corner pivots about it until
  its arc meets the ground and then rolls. The hip is where the two legs, hinged at the two
  ankles, meet (the upper intersection of two circles of radius ``l2``), so both contact points
  are on the ground by construction. The two attitude rates are set at touchdown so that the
  front ankle is held still and the back ankle pushes off at ``push_off_rate_rad_s``.
* **Single stance** ``[t_k + T_ds, t_{k+1})``: the stance leg angle is a quintic joining the
  values, rates and accelerations of the two double stances; the stance ankle extends to its
  mid-stance angle, holds, and starts the push-off before the next touchdown; the hip follows
  from the stance foot on the ground. The swing ankle retracts to its stop (the flip-up) after
  toe-off; the swing leg angle is a quintic from toe-off to the start of the descent, which
  begins a fixed delay after the hip's highest point (where a kneeless leg has room to pass).
* Every join matches values, first and second derivatives, so the truth is C2 everywhere except
  at a heel corner's hand-over from pivoting to rolling, where the hip acceleration jumps by
  ``R f_dot^2`` (the sole profile's curvature jumps there too).

The step length (distance between successive touchdown points) and the period of every step are
drawn from normal distributions (clipped at 3 standard deviations); each stance foot's attitude
at the next touchdown is solved so that the touchdown falls at the drawn length.

Loads and torques
-----------------
Total normal force ``M (g + y_com'')`` with the centre of mass from the Table 1 leg-pair masses
(outer centre of mass ``l - a`` below the hip on the outer leg, inner ``b`` below it on the
inner). In double stance it passes from the back foot to the front one along a C2 smoothstep
(two contacts with friction are statically indeterminate; a smooth transfer is the plausible
choice). The hip torque is the inverse dynamics of the swing leg hanging from the moving hip
(the torque the hip motor must apply to produce the prescribed swing), interpolated linearly
across double stance; the torque of a loaded ankle balances the normal force's moment about the
ankle, positive in the ``+psi`` (toe-down) sense; an unloaded (massless) foot needs none.

Modules: :mod:`.jet` (Taylor arithmetic), :mod:`.parameters` (:class:`GaitParameters`,
:class:`Step`), :mod:`.geometry` (legs and feet on the ground), :mod:`.plan` (the step plan),
:mod:`.stepper` (poses between the joins), :mod:`.truth` (the truth records).
"""

from .jet import Jet
from .parameters import INNER, OUTER, GaitParameters, Step
from .plan import plan_steps
from .truth import truth_at_times, truth_from_steps, walking_truth

__all__ = [
    "INNER",
    "OUTER",
    "GaitParameters",
    "Jet",
    "Step",
    "plan_steps",
    "truth_at_times",
    "truth_from_steps",
    "walking_truth",
]
