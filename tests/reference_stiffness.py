"""The dense tangent stiffness K = −∂f/∂x (pN/µm, symmetrized) of force terms, column by column
by central differences in NumPy: the reference the solvers' stiffness estimates are checked against."""

import numpy as np

from warp_rbc.model import State


def dense_stiffness(model, terms, rel_step: float = 1e-6) -> np.ndarray:
    st = State(model)
    x0 = model.rest_vertices_um
    n = 3 * model.n_vertices
    h = rel_step * model.mean_edge_um
    k = np.zeros((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = h
        fs = []
        for sgn in (1, -1):
            st.set_positions(x0 + sgn * d.reshape(-1, 3))
            st.f.zero_()
            for t in terms:
                t.apply(st)
            fs.append(st.forces_pN().ravel())
        k[:, j] = -(fs[0] - fs[1]) / (2 * h)
    return 0.5 * (k + k.T)
