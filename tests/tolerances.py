"""Named numerical tolerances of the test suite, each with the reason for its value."""

#: Compiled M_e, h_e vs Pinocchio's CRBA / nonLinearEffects (issue target). Both are
#: straight double-precision evaluations of the same quantities: 1e-9 leaves six
#: orders of magnitude of margin over round-off and catches any modelling difference.
PINOCCHIO_RTOL = 1e-9
#: Absolute floor for entries that are structurally zero in one and round-off in the
#: other (kg m^2 or N m); far below any physical entry (>= 1e-3 here).
PINOCCHIO_ATOL = 1e-12

#: Symmetry of M is exact by construction (one expression per pair): round-off only.
SYMMETRY_ATOL = 1e-14

#: Relative drift of total energy over one second of unforced flow (issue target),
#: integrated by DOP853 at rtol = atol = INTEGRATOR_TOL.
ENERGY_DRIFT_REL = 1e-9
INTEGRATOR_TOL = 1e-12

#: Velocity of the new stance foot after a rigid impact (m/s): it solves a linear
#: system with condition numbers ~1e3-1e5, so 1e-10 is round-off level.
IMPACT_FOOT_VELOCITY_ATOL = 1e-10
#: Angular momentum about the impact point, relative (kg m^2/s).
IMPACT_MOMENTUM_RTOL = 1e-10

#: Pinned vs extended model through central differences of the stance-foot Jacobian
#: (step FD_STEP): truncation error ~ step^2 * |d3 J| ~ 1e-8; 1e-6 relative is safe.
FD_STEP = 1e-5
FD_RTOL = 1e-6

#: URDF re-import must reproduce M and h to round-off (same numbers, same algorithm).
ROUNDTRIP_RTOL = 1e-12

#: Second central differences at FD_STEP: round-off ~ eps * |f| / FD_STEP^2 ~ 2e-6 for
#: |f| ~ 1 (rad), truncation ~ FD_STEP^2 |f''''| ~ 1e-10; 1e-4 leaves margin for both.
FD2_TOL = 1e-4

#: Compass eigenvalues of the stable 3 deg gait (tests/test_compass_gait.py, FD there,
#: against the Goswami et al. reference): to the 5-6 digits quoted.
COMPASS_EIGENVALUES = (-0.19973 + 0.54448j, -0.19973 - 0.54448j, 0.131573)
COMPASS_ATOL = 2e-5

#: BMI engine (tests/test_bmi.py). Delta = N theta with orthonormal N: components along
#: gauge (null) directions are round-off of an (r x p) product, ~1e-15; 1e-10 is safe.
BMI_GAUGE_ATOL = 1e-10
#: Convex-hull LP (Clarabel, interior point, 1e-8 gap): weights and distances to 1e-6.
BMI_HULL_ATOL = 1e-6
#: Linear and trust-region constraints of a BMI step hold to the SOC/LP accuracy, ~1e-8.
BMI_LINEAR_ATOL = 1e-6

#: Gait optimization (tests/test_gait_optimization.py). The CMT re-integrated by DOP853
#: interval by interval from each node vs the collocation's Simpson quadrature of |u dq|
#: on the stored 60-interval gaits: measured 0.39 % (fivelink), 0.95 % (biped3d); the kinks
#: of the integrand where a joint's power changes sign are resolved to O(h). 5 %. (The
#: whole-step re-integration, 7.8 % off on biped3d, also holds the open-loop drift: its
#: end state is 0.18 rad from the collocated one.)
CMT_QUADRATURE_RTOL = 0.05
#: CMT of the 20-interval fivelink optimum vs the stored 60-interval one: measured
#: 16.5 % (the coarse quadrature under-counts the work at those kinks); a wrong objective
#: or a phase that did not run changes it by factors. 25 %.
COARSE_CMT_RTOL = 0.25
#: The guess pose solves two position conditions by Gauss-Newton to 1e-12 m; 1e-9 m.
GUESS_POSE_ATOL = 1e-9
#: Three-link walker (tests/test_synth_cli.py): A11 eigenvalues of the collocation route
#: (the CLI) vs central differences (step 1e-5) of the event-located map at DOP853
#: 1e-12: the difference quotient carries ~1e-12 / 1e-5 = 1e-7 of integration error
#: per entry; measured: eigenvalues to 3.3e-9, matrix entries to 1.1e-8; 1e-6 leaves
#: margin for other machines and is far below the dominant eigenvalue (~0.89).
WALKER_A11_FD_ATOL = 1e-6

#: Design (tests/test_design.py). A spectral radius recomputed from a saved and loaded
#: design repeats the same arithmetic on the same numbers (JSON keeps every float
#: digit): only eigenvalue round-off differs, ~1e-15 relative; 1e-12.
DESIGN_RECOMPUTE_RTOL = 1e-12
#: The same closed loop through two gauges of H (H and T H, entries 1e3 and 1): each
#: A11 comes from the collocation at DESIGN_COLLOCATION_TOL = 1e-8, within ~1.4e-9 of
#: CVODES relative to max |A11| (bench/poincare.py), so they agree to a few 1e-9
#: (measured 1.4e-9 on biped3d), not to round-off. 1e-8.
REGAUGE_A11_RTOL = 1e-8
#: d sigma_max(du/dx)/d xi vs central differences at step 1e-6: truncation ~1e-12
#: relative, round-off ~ eps / 1e-6 ~ 2e-10 relative; 1e-5 leaves margin for a nearly
#: repeated top singular value (then sigma_max is only one-sidedly smooth).
DESIGN_FEEDBACK_FD_RTOL = 1e-5

#: velocity_error_start's (1 + fraction) v against the decimal factors 0.1 and 1.9: one
#: rounding of 1 + fraction (1 - 0.9 = 0.09999999999999998) and one of the product,
#: ~3e-16 relative; 1e-15.
VELOCITY_START_RTOL = 1e-15
#: High-gain L0 = [2 w C+; w^2 C+] times C against 2 w I and w^2 I (fivelink's link
#: pitches, cond(C) = 5.4, w = 40 rad/s): round-off ~ w^2 cond(C) eps ~ 2e-12 (measured
#: 3.7e-12); 1e-9 (1/s^2).
HIGH_GAIN_ATOL = 1e-9
#: Sec. 6 experiments on fivelink (tests/test_experiments.py), stable stored orbit with a
#: 40 rad/s high-gain observer and the paper's 90 % velocity-estimate error. Estimation
#: error after two steps relative to the initial one: the double pole at -40 1/s alone
#: gives ~exp(-40 * 1.1) ~ 1e-19; measured 1e-13 (round-off floor); 1e-8 leaves margin.
EXPERIMENT_ESTIMATION_REDUCTION = 1e-8
#: Distance to the orbit after six steps relative to after the first: the orbit's
#: dominant Poincare eigenvalue (~0.75) over five steps gives ~0.24 (measured 0.236);
#: 0.5 fails for a walk that does not converge at that rate's order.
EXPERIMENT_DISTANCE_REDUCTION = 0.5
#: Push check: m (v_com pushed - v_com unpushed) along the force at the end of the window
#: vs the impulse F dt: the stance foot's reaction differs between the runs by little over
#: 0.11 s (measured 2 %); 10 % still rejects a force applied twice, in the wrong axis or
#: over the wrong window.
PUSH_IMPULSE_RTOL = 0.1
#: Stick figures: points recomputed along the kinematic chain from body rotations and the
#: spec's offsets vs the model's compiled point functions: round-off of a few products.
SKELETON_ATOL = 1e-12
#: Phase curves across an end of their widened range, evaluated 1e-10 of the range
#: inside and outside: the two sides differ by the next-higher derivative times that
#: offset (biped3d's ends: q*'' ~ 5e2 per rad^2, range 0.3 rad: <= 1e-7 relative to
#: max(1, |q*|)); a jump of the continuation in q* or q*' is of order 1.
PHASE_END_CONTINUITY_RTOL = 1e-5
#: The continuation's SX form (compiled controllers) against its numpy form: the same
#: series and tangent, round-off of the series sum (~1e-13 measured); 1e-10.
PHASE_CONTINUATION_ATOL = 1e-10

#: Event-based curve updates (tests/test_event.py). Central-difference step in beta
#: (rad) of the event-located one-step map at DOP853 1e-12. The map is strongly curved
#: in beta (the correction acts through the phase curve's end, where the degree-60
#: series has large derivatives): the truncation error of the quotient is c h^2 with
#: c ~ 5e3 (fivelink) to 1e4 (biped3d) relative to max |B| (measured: 4.7e-7 / 9.6e-7
#: at h = 1e-5, exactly 1e2 times their values at 1e-4), so h = 1e-5 sits at the
#: target; at 2e-6 truncation is ~4e-8 and the integration error ~1e-12 / (2 h max|B|)
#: ~ 5e-12 / 1e-5 ~ 4e-9 (max |B| ~ 70-90).
EVENT_FD_STEP = 2e-6
#: B_d = dP_d/dbeta from the variational parameter columns vs those central
#: differences, relative to max |B_d| (issue target): the ~4e-8 FD error above
#: (measured 2.4e-8-3.8e-8 on biped3d) plus CVODES's ~1e-10; 25x margin.
EVENT_B_FD_RTOL = 1e-6
#: A_d with the parameter columns vs state_feedback_jacobian's factors: the same
#: route, CVODES choosing its steps for a larger state; each accurate to ~4e-10
#: (reltol = abstol = 1e-12; measured 4.4e-11 on fivelink), relative to max |P|.
EVENT_A_REPEAT_RTOL = 1e-8
#: The one-step map from the orbit's post-impact state x*_d at beta = 0 vs x*_{d+1}
#: (rad, rad/s): the stored orbits close to ~3e-12 relative (their periodicity error)
#: and one DOP853 step at 1e-12 adds ~1e-11 (measured 1.7e-11); a beta of the basis
#: moves the end state by ~70 |beta|.
EVENT_ORBIT_ATOL = 1e-9
#: The event basis in Chebyshev coefficients evaluated by numpy (dyadic coefficients):
#: round-off of a length-63 series sum of O(1) terms, times the phase scale
#: 2 / |tau_end - tau_start| ~ 5 for slopes; measured <= 3.6e-15 (slopes), 3e-16 (z, dz).
EVENT_BASIS_ATOL = 1e-13
#: Torque at the step's start with and without a cubic correction, relative to max |u|:
#: the cubic's second derivative vanishes there too, so only round-off of the
#: decoupling solve remains (k0 ~ 8.5e4 times ~1e-16 errors); measured 5e-13.
EVENT_TORQUE_RTOL = 1e-9
#: Round-off only: the law's scaling (one product with beta_max / peak), the SVD of a
#: planted 3 x 4 PBH matrix, two orderings of products of three 5 x 5 matrices: a few
#: ulps, ~1e-15 relative; 1e-13.
EVENT_ROUNDOFF_RTOL = 1e-13

#: Periodic LQR (tests/test_periodic.py): the Riccati recursion, run to a relative change
#: of 1e-12 per sweep, against scipy's DARE of the system lifted to one stride (Schur
#: method, ~1e-13 relative on these well-conditioned weights); 1e-9 leaves margin for
#: both and is far below any difference in the gains' meaning.
PERIODIC_DARE_RTOL = 1e-9
#: A periodic SDP's optimum against its closed form: Clarabel's gap and feasibility
#: tolerances of 1e-7 put the optimal sigma within ~1e-7 relative (the radius is
#: beta / sqrt(sigma)); measured 1.3e-7 on the diagonal case; 1e-5.
PERIODIC_SDP_RTOL = 1e-5
