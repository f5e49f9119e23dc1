"""Test-only kernels of the integrator checks (tests/test_closed_form_dynamics.py).

They were in solver/kernel.py; they call the production Zhai update
(:func:`solver.kernel.zhai_step`, :func:`solver.kernel.zhai_parameters`) and mode shapes
(:func:`solver.kernel.shapes_at`), so what they check is the solver's integrator. The whole
production kernel is checked against closed forms in tests/test_kernel_closed_form.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from solver.kernel import shapes_at, zhai_parameters, zhai_step

#: Compiled without numba's on-disk cache: a cached function is recompiled only when its own
#: file changes, so a cached kernel here would keep running an old copy of zhai_step after
#: solver/kernel.py changed (the very thing these tests must see).
jit = njit(nogil=True)


@jit
def zhai_linear_kernel(minv, k, c, force, dt, n_steps, x, v, out_x, out_a):
    """Zhai's method on M x'' + C x' + K x = f(t_n) (dense K, C; diagonal M; force (n_steps, n)).

    Used by the integrator checks (single DOF, quarter car). Writes x_n and a_n of every step.
    """
    n = x.shape[0]
    a = np.zeros(n)
    a_prev = np.zeros(n)
    for step in range(n_steps):
        for i in range(n):
            s = force[step, i]
            for j in range(n):
                s -= k[i, j] * x[j] + c[i, j] * v[j]
            a[i] = s * minv[i]
            out_x[step, i] = x[i]
            out_a[step, i] = a[i]
        psi, phi = zhai_parameters(step)
        zhai_step(x, v, a, a_prev, dt, psi, phi)


@jit
def moving_loads_kernel(basis, length, n_harm, kz, cz, mz_inv, load_layer, loads, x_loads0,
                        speed, dt, n_steps, qz, vqz, probe_x, out_w):
    """Constant vertical point loads moving at ``speed`` over the modal track (no vehicle).

    Writes the deflection of layer ``load_layer`` at the fixed point ``probe_x`` every step
    (and, in column 1, under the first load). qz, vqz (n_m, nz) C-contiguous, in/out.
    """
    n_m = kz.shape[0]
    nz = kz.shape[1]
    nl = loads.shape[0]
    phi = np.zeros(n_m)
    phip = np.zeros(n_m)
    f = np.zeros((n_m, nz))
    a = np.zeros((n_m, nz))
    a_prev = np.zeros((n_m, nz))
    nq = n_m * nz
    shapes_at(basis, length, n_harm, probe_x, phip)
    for step in range(n_steps):
        t = step * dt
        for m in range(n_m):
            for i in range(nz):
                f[m, i] = 0.0
        w_under = 0.0
        for l in range(nl):
            xl = x_loads0[l] + speed * t
            if basis == 0:
                xl = xl - length * np.floor(xl / length)
            elif xl < 0.0 or xl > length:
                continue
            shapes_at(basis, length, n_harm, xl, phi)
            for m in range(n_m):
                f[m, load_layer] += 2.0 / length * loads[l] * phi[m]
                if l == 0:
                    w_under += phi[m] * qz[m, load_layer]
        wp = 0.0
        for m in range(n_m):
            wp += phip[m] * qz[m, load_layer]
            for i in range(nz):
                s = f[m, i]
                for j in range(nz):
                    s -= kz[m, i, j] * qz[m, j] + cz[m, i, j] * vqz[m, j]
                a[m, i] = s * mz_inv[i]
        out_w[step, 0] = wp
        out_w[step, 1] = w_under
        psi, ph = zhai_parameters(step)
        zhai_step(qz.reshape(nq), vqz.reshape(nq), a.reshape(nq), a_prev.reshape(nq), dt, psi, ph)
