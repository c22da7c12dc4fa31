"""Method ``"dop853"``: compiled Dormand-Prince 8(5,3) with scipy's ``DOP853`` step control.

The same 7-state problem as :mod:`propagation.methods.rk45` (Vincenzi sec. 1: Euler's equations
with a
full inertia tensor, quaternion kinematics ``q_dot = 1/2 q ⊗ [omega_B, 0]``), integrated by the
8th-order method of Hairer, Norsett & Wanner ("Solving Ordinary Differential Equations I",
sec. II.10, code DOP853) as scipy implements it in ``scipy.integrate.DOP853``:

* the 12-stage tableau and its coefficients (copied below from scipy, which took them from
  Hairer's Fortran code);
* the error norm ``|h| e5^2 / sqrt((e5^2 + 0.01 e3^2) n)`` of the 5th- and 3rd-order
  estimators scaled by ``atol + rtol max(|y|, |y_new|)``;
* the controller of scipy's Runge-Kutta base class (safety 0.9, factors clipped to
  [0.2, 10], no growth right after a rejection, exponent -1/8) and its initial step selection
  for a 7th-order estimator;
* the 7th-order dense output (three extra stages, evaluated only for steps that contain output
  samples, as ``solve_ivp(t_eval=...)`` does).

It therefore takes the same steps as ``solve_ivp(method="DOP853")`` and agrees with it to
rounding (tests/test_dop853.py). Like ``"rk45"`` the quaternion is not renormalised inside the
integrator; the finishing pass reports its drift as ``max_quat_norm_error``. The kernel runs in
chunks, so ``max_steps`` (attempted steps) and ``cancel`` work as in ``"rk45"``: both methods
run through one driver, :mod:`propagation.methods.rk_driver` (checks, chunks, limits, step control).

Defaults: ``rtol`` = :data:`DEFAULT_RTOL`, ``atol`` = :data:`DEFAULT_ATOL`, those of
``"rk45"``, so switching the method changes only the integrator: at equal tolerances DOP853
takes far fewer (costlier) steps and is more accurate per step. A callable torque cannot run
in the compiled kernel: ``"dop853"`` then runs scipy's ``DOP853`` itself through ``solve_ivp``
with the lean numpy right-hand side (:func:`propagation.core.dynamics.fast_state_rhs`) and says so
in the notes. Timings against scipy, LSODA and numbalsoda: ``benchmarks/bench_propagators.py``.
"""

from __future__ import annotations

import math

import numpy as np
from attitude_lab.propagation.core.jit import njit
from attitude_lab.propagation.core.limits import CancelToken, Cost, WorkInputs
from attitude_lab.propagation.methods.base import MethodResult, Problem
from attitude_lab.propagation.methods.rk45 import DEFAULT_ATOL, DEFAULT_RTOL, dormand_prince_cost
from attitude_lab.propagation.methods.rk_driver import (
    STATUS_LIMIT,
    STATUS_MORE,
    STATUS_OK,
    STATUS_TOO_SMALL_STEP,
    CompiledKernel,
    begin_integration,
    clip_step,
    control_step,
    dissipative_rhs,
    load_state,
    next_step,
    rigid_rhs,
    run_chunked,
    store_state,
)

__all__ = ["CHUNK_WORK", "DEFAULT_ATOL", "DEFAULT_RTOL", "KERNEL", "run"]

# The controller's exponent (its constants are in propagation.methods.rk_driver).
_ERROR_EXPONENT = -1.0 / 8.0  # -1 / (error estimator order 7 + 1)

# --- DOP853 coefficients, as in scipy.integrate._ivp.dop853_coefficients (Hairer's DOP853) ---
_N_STAGES = 12
_N_STAGES_EXTENDED = 16
_INTERPOLATOR_POWER = 7

_C = np.array(
    [
        0.0,
        0.526001519587677318785587544488e-01,
        0.789002279381515978178381316732e-01,
        0.118350341907227396726757197510,
        0.281649658092772603273242802490,
        0.333333333333333333333333333333,
        0.25,
        0.307692307692307692307692307692,
        0.651282051282051282051282051282,
        0.6,
        0.857142857142857142857142857142,
        1.0,
        1.0,
        0.1,
        0.2,
        0.777777777777777777777777777778,
    ]
)

_A = np.zeros((_N_STAGES_EXTENDED, _N_STAGES_EXTENDED))
_A[1, 0] = 5.26001519587677318785587544488e-2

_A[2, 0] = 1.97250569845378994544595329183e-2
_A[2, 1] = 5.91751709536136983633785987549e-2

_A[3, 0] = 2.95875854768068491816892993775e-2
_A[3, 2] = 8.87627564304205475450678981324e-2

_A[4, 0] = 2.41365134159266685502369798665e-1
_A[4, 2] = -8.84549479328286085344864962717e-1
_A[4, 3] = 9.24834003261792003115737966543e-1

_A[5, 0] = 3.7037037037037037037037037037e-2
_A[5, 3] = 1.70828608729473871279604482173e-1
_A[5, 4] = 1.25467687566822425016691814123e-1

_A[6, 0] = 3.7109375e-2
_A[6, 3] = 1.70252211019544039314978060272e-1
_A[6, 4] = 6.02165389804559606850219397283e-2
_A[6, 5] = -1.7578125e-2

_A[7, 0] = 3.70920001185047927108779319836e-2
_A[7, 3] = 1.70383925712239993810214054705e-1
_A[7, 4] = 1.07262030446373284651809199168e-1
_A[7, 5] = -1.53194377486244017527936158236e-2
_A[7, 6] = 8.27378916381402288758473766002e-3

_A[8, 0] = 6.24110958716075717114429577812e-1
_A[8, 3] = -3.36089262944694129406857109825
_A[8, 4] = -8.68219346841726006818189891453e-1
_A[8, 5] = 2.75920996994467083049415600797e1
_A[8, 6] = 2.01540675504778934086186788979e1
_A[8, 7] = -4.34898841810699588477366255144e1

_A[9, 0] = 4.77662536438264365890433908527e-1
_A[9, 3] = -2.48811461997166764192642586468
_A[9, 4] = -5.90290826836842996371446475743e-1
_A[9, 5] = 2.12300514481811942347288949897e1
_A[9, 6] = 1.52792336328824235832596922938e1
_A[9, 7] = -3.32882109689848629194453265587e1
_A[9, 8] = -2.03312017085086261358222928593e-2

_A[10, 0] = -9.3714243008598732571704021658e-1
_A[10, 3] = 5.18637242884406370830023853209
_A[10, 4] = 1.09143734899672957818500254654
_A[10, 5] = -8.14978701074692612513997267357
_A[10, 6] = -1.85200656599969598641566180701e1
_A[10, 7] = 2.27394870993505042818970056734e1
_A[10, 8] = 2.49360555267965238987089396762
_A[10, 9] = -3.0467644718982195003823669022

_A[11, 0] = 2.27331014751653820792359768449
_A[11, 3] = -1.05344954667372501984066689879e1
_A[11, 4] = -2.00087205822486249909675718444
_A[11, 5] = -1.79589318631187989172765950534e1
_A[11, 6] = 2.79488845294199600508499808837e1
_A[11, 7] = -2.85899827713502369474065508674
_A[11, 8] = -8.87285693353062954433549289258
_A[11, 9] = 1.23605671757943030647266201528e1
_A[11, 10] = 6.43392746015763530355970484046e-1

_A[12, 0] = 5.42937341165687622380535766363e-2
_A[12, 5] = 4.45031289275240888144113950566
_A[12, 6] = 1.89151789931450038304281599044
_A[12, 7] = -5.8012039600105847814672114227
_A[12, 8] = 3.1116436695781989440891606237e-1
_A[12, 9] = -1.52160949662516078556178806805e-1
_A[12, 10] = 2.01365400804030348374776537501e-1
_A[12, 11] = 4.47106157277725905176885569043e-2

_A[13, 0] = 5.61675022830479523392909219681e-2
_A[13, 6] = 2.53500210216624811088794765333e-1
_A[13, 7] = -2.46239037470802489917441475441e-1
_A[13, 8] = -1.24191423263816360469010140626e-1
_A[13, 9] = 1.5329179827876569731206322685e-1
_A[13, 10] = 8.20105229563468988491666602057e-3
_A[13, 11] = 7.56789766054569976138603589584e-3
_A[13, 12] = -8.298e-3

_A[14, 0] = 3.18346481635021405060768473261e-2
_A[14, 5] = 2.83009096723667755288322961402e-2
_A[14, 6] = 5.35419883074385676223797384372e-2
_A[14, 7] = -5.49237485713909884646569340306e-2
_A[14, 10] = -1.08347328697249322858509316994e-4
_A[14, 11] = 3.82571090835658412954920192323e-4
_A[14, 12] = -3.40465008687404560802977114492e-4
_A[14, 13] = 1.41312443674632500278074618366e-1

_A[15, 0] = -4.28896301583791923408573538692e-1
_A[15, 5] = -4.69762141536116384314449447206
_A[15, 6] = 7.68342119606259904184240953878
_A[15, 7] = 4.06898981839711007970213554331
_A[15, 8] = 3.56727187455281109270669543021e-1
_A[15, 12] = -1.39902416515901462129418009734e-3
_A[15, 13] = 2.9475147891527723389556272149
_A[15, 14] = -9.15095847217987001081870187138


_B = _A[_N_STAGES, :_N_STAGES]

_E3 = np.zeros(_N_STAGES + 1)
_E3[:-1] = _B.copy()
_E3[0] -= 0.244094488188976377952755905512
_E3[8] -= 0.733846688281611857341361741547
_E3[11] -= 0.220588235294117647058823529412e-1

_E5 = np.zeros(_N_STAGES + 1)
_E5[0] = 0.1312004499419488073250102996e-1
_E5[5] = -0.1225156446376204440720569753e1
_E5[6] = -0.4957589496572501915214079952
_E5[7] = 0.1664377182454986536961530415e1
_E5[8] = -0.3503288487499736816886487290
_E5[9] = 0.3341791187130174790297318841
_E5[10] = 0.8192320648511571246570742613e-1
_E5[11] = -0.2235530786388629525884427845e-1

# First 3 coefficients are computed separately.
_D = np.zeros((_INTERPOLATOR_POWER - 3, _N_STAGES_EXTENDED))
_D[0, 0] = -0.84289382761090128651353491142e1
_D[0, 5] = 0.56671495351937776962531783590
_D[0, 6] = -0.30689499459498916912797304727e1
_D[0, 7] = 0.23846676565120698287728149680e1
_D[0, 8] = 0.21170345824450282767155149946e1
_D[0, 9] = -0.87139158377797299206789907490
_D[0, 10] = 0.22404374302607882758541771650e1
_D[0, 11] = 0.63157877876946881815570249290
_D[0, 12] = -0.88990336451333310820698117400e-1
_D[0, 13] = 0.18148505520854727256656404962e2
_D[0, 14] = -0.91946323924783554000451984436e1
_D[0, 15] = -0.44360363875948939664310572000e1

_D[1, 0] = 0.10427508642579134603413151009e2
_D[1, 5] = 0.24228349177525818288430175319e3
_D[1, 6] = 0.16520045171727028198505394887e3
_D[1, 7] = -0.37454675472269020279518312152e3
_D[1, 8] = -0.22113666853125306036270938578e2
_D[1, 9] = 0.77334326684722638389603898808e1
_D[1, 10] = -0.30674084731089398182061213626e2
_D[1, 11] = -0.93321305264302278729567221706e1
_D[1, 12] = 0.15697238121770843886131091075e2
_D[1, 13] = -0.31139403219565177677282850411e2
_D[1, 14] = -0.93529243588444783865713862664e1
_D[1, 15] = 0.35816841486394083752465898540e2

_D[2, 0] = 0.19985053242002433820987653617e2
_D[2, 5] = -0.38703730874935176555105901742e3
_D[2, 6] = -0.18917813819516756882830838328e3
_D[2, 7] = 0.52780815920542364900561016686e3
_D[2, 8] = -0.11573902539959630126141871134e2
_D[2, 9] = 0.68812326946963000169666922661e1
_D[2, 10] = -0.10006050966910838403183860980e1
_D[2, 11] = 0.77771377980534432092869265740
_D[2, 12] = -0.27782057523535084065932004339e1
_D[2, 13] = -0.60196695231264120758267380846e2
_D[2, 14] = 0.84320405506677161018159903784e2
_D[2, 15] = 0.11992291136182789328035130030e2

_D[3, 0] = -0.25693933462703749003312586129e2
_D[3, 5] = -0.15418974869023643374053993627e3
_D[3, 6] = -0.23152937917604549567536039109e3
_D[3, 7] = 0.35763911791061412378285349910e3
_D[3, 8] = 0.93405324183624310003907691704e2
_D[3, 9] = -0.37458323136451633156875139351e2
_D[3, 10] = 0.10409964950896230045147246184e3
_D[3, 11] = 0.29840293426660503123344363579e2
_D[3, 12] = -0.43533456590011143754432175058e2
_D[3, 13] = 0.96324553959188282948394950600e2
_D[3, 14] = -0.39177261675615439165231486172e2
_D[3, 15] = -0.14972683625798562581422125276e3
# --- end of the coefficients ---
_A_MAIN = np.ascontiguousarray(_A[:_N_STAGES, :_N_STAGES])
_E3 = np.ascontiguousarray(_E3)
_E5 = np.ascontiguousarray(_E5)
for _arr in (_A, _A_MAIN, _B, _C, _E3, _E5, _D):
    _arr.flags.writeable = False  # constants, frozen into the compiled kernel
del _arr

# Work units (one per step attempt, one per sample) per kernel call: a DOP853 step costs ~2.5
# RK45 steps, so half rk45's chunk keeps a cancel check every ~10-30 ms.
CHUNK_WORK = 32_768


@njit(cache=True, nogil=True)
def _dop853_chunk(
    t_eval,
    inertia,
    inv_inertia,
    torque,
    lam,
    rtol,
    atol,
    max_step,
    first_step,
    y,
    y_new,
    f,
    k,
    fd,
    fstate,
    istate,
    max_work,
    max_steps,
    q_out,
    w_out,
):  # pragma: no cover - compiled
    """Advance by at most ``max_work`` work units, resumably (see :func:`rk45._dopri45_chunk`).

    A transcription of scipy's ``DOP853._step_impl``, ``_estimate_error_norm``,
    ``_dense_output_impl`` / ``Dop853DenseOutput`` and ``solve_ivp``'s ``t_eval`` loop. State:
    ``y``, ``y_new``, ``f`` (7,), the extended stages ``k`` (16, 7), the dense-output
    coefficients ``fd`` (7, 7), ``fstate`` (4,), ``istate`` (5,). Samples are written into
    ``q_out`` (N, 4) and ``w_out`` (N, 3). Returns a status code.
    """
    n = 7  # the 7-state problem (y is (7,)): a constant trip count lets LLVM unroll
    n_out = t_eval.shape[0]
    t_bound = t_eval[n_out - 1]
    y_stage = np.empty(n)
    work = 0

    begin_integration(
        t_eval, y, f, fstate, istate, first_step, max_step, rtol, atol, inertia, inv_inertia,
        torque, lam, 7,
    )  # fmt: skip
    t, h_abs, t_new, h, n_steps, n_rejected, n_fev, i_out, phase = load_state(fstate, istate)
    status = STATUS_MORE
    while True:
        if phase == 2:
            # Dop853DenseOutput: y = y_old + x (1-x) x (1-x) ... nested over F[6], ..., F[0].
            while i_out < n_out and t_eval[i_out] <= t_new and work < max_work:
                x = (t_eval[i_out] - t) / h
                x1 = 1.0 - x
                for j in range(n):
                    acc = fd[6, j] * x
                    acc = (acc + fd[5, j]) * x1
                    acc = (acc + fd[4, j]) * x
                    acc = (acc + fd[3, j]) * x1
                    acc = (acc + fd[2, j]) * x
                    acc = (acc + fd[1, j]) * x1
                    acc = (acc + fd[0, j]) * x
                    if j < 4:
                        q_out[i_out, j] = acc + y[j]
                    else:
                        w_out[i_out, j - 4] = acc + y[j]
                i_out += 1
                work += 1
            if i_out < n_out and t_eval[i_out] <= t_new:
                break  # chunk used up inside the dense output; resume there
            t = t_new
            for j in range(n):
                y[j] = y_new[j]
                f[j] = k[12, j]
            phase = 1
            if t - t_bound >= 0.0:
                status = STATUS_OK
                break
        if work >= max_work:
            break
        if n_steps + n_rejected >= max_steps:
            status = STATUS_LIMIT
            break

        h_abs, min_step = clip_step(t, h_abs, max_step)

        accepted = False
        rejected = False
        too_small = False
        while not accepted:
            if not h_abs >= min_step:  # also stops a NaN step
                too_small = True
                break
            if n_steps + n_rejected >= max_steps:
                break
            t_new, h, h_abs = next_step(t, h_abs, t_bound)

            # rk_step: K[s] = f(y + (K[:s]^T A[s, :s]) h), y_new = y + h K[:12]^T B.
            for j in range(n):
                k[0, j] = f[j]
            for s in range(1, 12):
                for j in range(n):
                    acc = 0.0
                    for m in range(s):
                        acc += k[m, j] * _A_MAIN[s, m]
                    y_stage[j] = y[j] + acc * h
                if lam == 0.0:  # the rigid body: exactly rigid_rhs (rk_driver.model_rhs)
                    rigid_rhs(y_stage, inertia, inv_inertia, torque, k[s])
                else:
                    dissipative_rhs(y_stage, inertia, inv_inertia, torque, lam, k[s])
            for j in range(n):
                acc = 0.0
                for m in range(12):
                    acc += k[m, j] * _B[m]
                y_new[j] = y[j] + h * acc
            if lam == 0.0:
                rigid_rhs(y_new, inertia, inv_inertia, torque, k[12])
            else:
                dissipative_rhs(y_new, inertia, inv_inertia, torque, lam, k[12])
            n_fev += 12
            work += 1

            # _estimate_error_norm: 5th- and 3rd-order estimators, scaled.
            s5 = 0.0
            s3 = 0.0
            for j in range(n):
                scale = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                a5 = 0.0
                a3 = 0.0
                for m in range(13):
                    a5 += k[m, j] * _E5[m]
                    a3 += k[m, j] * _E3[m]
                e5 = a5 / scale
                e3 = a3 / scale
                s5 += e5 * e5
                s3 += e3 * e3
            err5_2 = math.sqrt(s5) ** 2  # scipy: np.linalg.norm(err5) ** 2
            err3_2 = math.sqrt(s3) ** 2
            if err5_2 == 0.0 and err3_2 == 0.0:
                error_norm = 0.0
            else:
                error_norm = abs(h) * err5_2 / math.sqrt((err5_2 + 0.01 * err3_2) * n)

            h_abs, accepted = control_step(error_norm, h_abs, rejected, _ERROR_EXPONENT)
            if not accepted:
                rejected = True
                n_rejected += 1
        if too_small:
            status = STATUS_TOO_SMALL_STEP
            break
        if not accepted:
            status = STATUS_LIMIT
            break
        n_steps += 1

        if i_out < n_out and t_eval[i_out] <= t_new:
            # _dense_output_impl: three extra stages from y_old (still in y), then F.
            for s in range(13, 16):
                for j in range(n):
                    acc = 0.0
                    for m in range(s):
                        acc += k[m, j] * _A[s, m]
                    y_stage[j] = y[j] + acc * h
                if lam == 0.0:  # the rigid body: exactly rigid_rhs (rk_driver.model_rhs)
                    rigid_rhs(y_stage, inertia, inv_inertia, torque, k[s])
                else:
                    dissipative_rhs(y_stage, inertia, inv_inertia, torque, lam, k[s])
            n_fev += 3
            for j in range(n):
                dy = y_new[j] - y[j]
                fd[0, j] = dy
                fd[1, j] = h * k[0, j] - dy
                fd[2, j] = 2.0 * dy - h * (k[12, j] + k[0, j])
                for r in range(4):
                    acc = 0.0
                    for m in range(16):
                        acc += _D[r, m] * k[m, j]
                    fd[3 + r, j] = h * acc
        phase = 2

    store_state(fstate, istate, t, h_abs, t_new, h, n_steps, n_rejected, n_fev, i_out, phase)
    return status


KERNEL = CompiledKernel(
    name="dop853",
    chunk=_dop853_chunk,
    n_stages=16,  # k (16, 7): 12 stages, the FSAL stage and 3 dense-output stages
    dense_shape=(7, 7),  # fd: the 7 coefficients of the dense output per state component
    scipy_method="DOP853",
    note="compiled DOP853 kernel (numba), scipy DOP853 step control and dense output",
)


def run(
    problem: Problem,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_step: float = np.inf,
    first_step: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> MethodResult:
    """Method ``"dop853"``: compiled DOP853 with scipy's step control (module docstring).

    Parameters
    ----------
    problem : the validated :class:`~propagation.methods.base.Problem`; samples at ``problem.t``.
    rtol : relative tolerance, ``>= 100 eps`` (default :data:`DEFAULT_RTOL` = 3e-14).
    atol : absolute tolerance, ``> 0`` (default :data:`DEFAULT_ATOL` = 3e-15).
    max_step : largest step [s], ``> 0`` (default ``inf``).
    first_step : initial step [s] in ``(0, t[-1] - t[0]]``; ``None`` selects it as scipy does.
    max_steps : work limit on attempted steps; ``None``:
        :data:`~propagation.core.limits.DEFAULT_MAX_STEPS` in the kernel,
        :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON` for a callable torque. Exceeding
        it raises :class:`~propagation.core.limits.WorkLimitExceeded`.
    cancel : token with ``is_set()``, checked between kernel chunks; raises
        :class:`~propagation.core.limits.PropagationCancelled`.

    Returns
    -------
    MethodResult with raw ``q`` (N, 4), ``omega_B`` (N, 3), accepted steps ``n_steps``,
    right-hand-side evaluations ``n_fev`` and ``extra["n_rejected"]``.
    """
    return run_chunked(
        KERNEL,
        problem,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        first_step=first_step,
        max_steps=max_steps,
        cancel=cancel,
        chunk_work=CHUNK_WORK,
    )


def cost(inputs: WorkInputs) -> Cost:
    """Cost model of ``"dop853"``: priced as ``"rk45"`` (same compiled driver and defaults;
    :func:`propagation.methods.rk45.dormand_prince_cost` bounds its 8th-order steps)."""
    return dormand_prince_cost(inputs, method="dop853", compiled=True)
