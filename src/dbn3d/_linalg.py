"""Small dense linear algebra for numba kernels: a 3x3 symmetric eigensolver."""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True, error_model="numpy", nogil=True)
def eigh3(a, w, v):
    """Eigen-decompose the symmetric 3x3 matrix ``a`` in place (cyclic Jacobi, float64).

    On return ``w`` (3,) holds the eigenvalues in ascending order and the columns of ``v``
    (3, 3) the matching unit eigenvectors. ``a`` is destroyed. Accurate to a few ulps, like
    Eigen's ``SelfAdjointEigenSolver`` that PCL uses (eigenvectors agree up to sign).
    """
    for i in range(3):
        for j in range(3):
            v[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(50):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        scale = a[0, 0] * a[0, 0] + a[1, 1] * a[1, 1] + a[2, 2] * a[2, 2]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):
                    akp = a[k, p]
                    akq = a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(3):
                    apk = a[p, k]
                    aqk = a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
                for k in range(3):
                    vkp = v[k, p]
                    vkq = v[k, q]
                    v[k, p] = c * vkp - s * vkq
                    v[k, q] = s * vkp + c * vkq
    for i in range(3):
        w[i] = a[i, i]
    # sort ascending (3 elements: insertion sort, moving eigenvector columns along)
    for i in range(1, 3):
        j = i
        while j > 0 and w[j - 1] > w[j]:
            w[j - 1], w[j] = w[j], w[j - 1]
            for k in range(3):
                v[k, j - 1], v[k, j] = v[k, j], v[k, j - 1]
            j -= 1
