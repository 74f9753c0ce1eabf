"""HumanEva-I's 20 end points as eetrack's 15 joints, and HumanEva's official error (§7).

Section numbers (§) refer to ``docs/humaneva-format.md``. eetrack's 15 joints
(docs/conventions.md) are HumanEva's common 15 joints in the same order; :data:`JOINT_ENDPOINTS`
names the end points averaged into each one (:func:`joints_from_endpoints`).
:func:`endpoints_from_joints` goes back by inverting the official construction (§5.4, §12):
every end point at its joint except the thorax's two, torsoProximal and headProximal (TRXO),
which the construction puts on either side of the thorax (:func:`torso_offset`).
:func:`official_error_mm` is ``@body_pose/error.m`` and ``error_rel.m`` on the end points,
:func:`official_terms_mm` its 15 (or 14) terms.
"""

from __future__ import annotations

import numpy as np

from eetrack.datasets.humaneva.pose import HEAD_LENGTH_M, TORSO_OFFSET_M
from eetrack.geometry.body import JOINT_NAMES
from eetrack.geometry.limbs import heading_yaw

__all__ = [
    "ENDPOINT_NAMES",
    "JOINT_ENDPOINTS",
    "endpoints_from_joints",
    "joints_from_endpoints",
    "official_error_mm",
    "official_terms_mm",
    "torso_offset",
]

#: the 20 end points of HumanEva's body_pose, in VideoPose3D's 20-joint order
ENDPOINT_NAMES = (
    "torsoDistal", "torsoProximal", "headProximal",
    "upperLArmProximal", "upperLArmDistal", "lowerLArmProximal", "lowerLArmDistal",
    "upperRArmProximal", "upperRArmDistal", "lowerRArmProximal", "lowerRArmDistal",
    "upperLLegProximal", "upperLLegDistal", "lowerLLegProximal", "lowerLLegDistal",
    "upperRLegProximal", "upperRLegDistal", "lowerRLegProximal", "lowerRLegDistal",
    "headDistal",
)
_E = {name: i for i, name in enumerate(ENDPOINT_NAMES)}
#: eetrack joint -> HumanEva end points averaged into it (§7; same order as HumanEva's 15)
JOINT_ENDPOINTS: dict[str, tuple[str, ...]] = {
    "pelvis": ("torsoDistal",),
    "thorax": ("torsoProximal", "headProximal"),
    "l_shoulder": ("upperLArmProximal",),
    "l_elbow": ("upperLArmDistal", "lowerLArmProximal"),
    "l_wrist": ("lowerLArmDistal",),
    "r_shoulder": ("upperRArmProximal",),
    "r_elbow": ("upperRArmDistal", "lowerRArmProximal"),
    "r_wrist": ("lowerRArmDistal",),
    "l_hip": ("upperLLegProximal",),
    "l_knee": ("upperLLegDistal", "lowerLLegProximal"),
    "l_ankle": ("lowerLLegDistal",),
    "r_hip": ("upperRLegProximal",),
    "r_knee": ("upperRLegDistal", "lowerRLegProximal"),
    "r_ankle": ("lowerRLegDistal",),
    "head": ("headDistal",),
}
assert tuple(JOINT_ENDPOINTS) == JOINT_NAMES
#: error_rel's terms (§7): head labels swapped, no pelvis term
_RELATIVE_TERMS = {**{k: v for k, v in JOINT_ENDPOINTS.items() if k != "pelvis"},
                   "thorax": ("torsoProximal", "headDistal"), "head": ("headProximal",)}


def joints_from_endpoints(endpoints: np.ndarray) -> np.ndarray:
    """Eetrack's 15 joints from HumanEva's 20 end points (:data:`JOINT_ENDPOINTS`).

    Parameters
    ----------
    endpoints : ndarray of shape (T, 20, 3)

    Returns
    -------
    ndarray of shape (T, 15, 3)
        :data:`eetrack.geometry.body.JOINT_NAMES` order.
    """
    endpoints = _check_endpoints(endpoints, "endpoints")
    return np.stack([endpoints[:, [_E[e] for e in ends]].mean(axis=1)
                     for ends in JOINT_ENDPOINTS.values()], axis=1)


def _torso_constraint(w: np.ndarray, v: np.ndarray, q: float, forward: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis equation of :func:`torso_offset` and its gradient in ``w``.

    With ``a = v - w`` (torsoProximal - torsoDistal), ``L1 = |a|``, ``u = a / L1``,
    ``θ = atan2(q, L1)``, ``f`` the unit part of ``forward`` orthogonal to ``u`` and the pelvis
    x axis ``x = -sinθ u + cosθ f`` (§12), ``|v + w - d x|² - |v - w|²`` with ``d`` = 50 mm is
    ``g = 4 v·w + 2 d L1 sinθ - 4 d x·w + d²`` (``|x| = 1``, ``x·a = -L1 sinθ``).

    Parameters
    ----------
    w, v, forward : ndarray of shape (T, 3)
        ``v`` = thorax - pelvis; ``forward`` unit.
    q : float
        ``r / 2``, metres.

    Returns
    -------
    g : ndarray of shape (T,)
        Square metres; 0 where the pelvis origin is ``L1`` from TRXO = thorax + ``w``.
    gradient : ndarray of shape (T, 3)
    """
    d = TORSO_OFFSET_M
    a = v - w
    L1 = np.linalg.norm(a, axis=-1, keepdims=True)
    u = a / L1
    along = np.sum(forward * u, axis=-1, keepdims=True)
    g = forward - along * u
    g_norm = np.linalg.norm(g, axis=-1, keepdims=True)
    f = g / g_norm
    hyp = np.sqrt(L1**2 + q**2)
    cos, sin = L1 / hyp, q / hyp
    x, z = -sin * u + cos * f, cos * u + sin * f
    value = (4.0 * np.sum(v * w, -1) + 2.0 * d * (L1 * sin)[:, 0]
             - 4.0 * d * np.sum(x * w, -1) + d**2)
    # (dx/da)ᵀ w: θ through L1 (dx/dθ = -z, dθ/dL1 = -q / hyp²), u and f through u
    # (du/da = (I - u uᵀ) / L1, df/du = -(I - f fᵀ)(u Fᵀ + (F·u) I) / |g|)
    w_f = w - np.sum(f * w, -1, keepdims=True) * f
    y = (-cos * (forward * np.sum(u * w_f, -1, keepdims=True) + along * w_f) / g_norm
         - sin * w)
    dx_da_w = (q / hyp**2 * np.sum(z * w, -1, keepdims=True) * u
               + (y - np.sum(u * y, -1, keepdims=True) * u) / L1)
    # d(L1 sinθ)/dL1 = sin³θ and dL1/dw = -u; dx/dw = -dx/da
    gradient = 4.0 * v - 2.0 * d * sin**3 * u - 4.0 * d * x + 4.0 * d * dx_da_w
    return value, gradient


def _torso_hessian(w: np.ndarray, v: np.ndarray, q: float, forward: np.ndarray,
                   step: float = 1e-6) -> np.ndarray:
    """(T, 3, 3): the Hessian of :func:`_torso_constraint`, central differences of its gradient."""
    columns = [(_torso_constraint(w + step * e, v, q, forward)[1]
                - _torso_constraint(w - step * e, v, q, forward)[1]) / (2.0 * step)
               for e in np.eye(3)]
    hessian = np.stack(columns, axis=-1)
    return (hessian + np.swapaxes(hessian, 1, 2)) / 2.0


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x`` with ``a x = b``, (N, k, k) and (N, k); NaN where ``a`` is singular or not finite."""
    ok = (np.isfinite(a).all(axis=(1, 2)) & np.isfinite(b).all(axis=1)
          & (np.linalg.det(np.where(np.isfinite(a), a, 0.0)) != 0.0))
    x = np.full(b.shape, np.nan)
    x[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return x


def _start(v: np.ndarray, h: np.ndarray, q: float, forward: np.ndarray, samples: int = 16,
           corrections: int = 3) -> np.ndarray:
    """(T, 3): the start of :func:`torso_offset`, NaN where the sphere misses the plane.

    The pelvis equation linearised at ``w = 0`` is a plane; ``samples`` points of its circle on
    the head sphere ``|h - w| = 316.103 mm`` are moved onto both equations by minimum-norm
    Gauss-Newton steps, and the one nearest the origin is the start. (The circle's point nearest
    the origin alone is no good start when the head lies nearly along the plane's normal: the
    whole circle is then nearly equidistant from the origin.)
    """
    g, n = _torso_constraint(np.zeros_like(v), v, q, forward)
    n_norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n_hat = n / n_norm
    height = -g[:, None] / n_norm - np.sum(n_hat * h, -1, keepdims=True)  # plane above h
    centre = h + height * n_hat
    radius = np.sqrt(HEAD_LENGTH_M**2 - height**2)
    e1 = np.cross(n_hat, np.eye(3)[np.argmin(np.abs(n_hat), axis=-1)])
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n_hat, e1)
    angle = 2.0 * np.pi * np.arange(samples) / samples
    w = centre[:, None] + radius[:, None] * (np.cos(angle)[:, None] * e1[:, None]
                                             + np.sin(angle)[:, None] * e2[:, None])
    T = len(v)
    w = w.reshape(T * samples, 3)
    vs, hs, fs = (np.repeat(a, samples, axis=0) for a in (v, h, forward))
    for _ in range(corrections):
        g, n = _torso_constraint(w, vs, q, fs)
        s = w - hs
        jac = np.stack([n, s], axis=1)  # (N, 2, 3)
        res = np.stack([g, (np.sum(s * s, -1) - HEAD_LENGTH_M**2) / 2.0], axis=-1)
        w = w - np.einsum("nji,nj->ni", jac, _solve(np.einsum("nij,nkj->nik", jac, jac), res))
    w = w.reshape(T, samples, 3)
    norm = np.linalg.norm(w, axis=-1)
    best = np.argmin(np.where(np.isfinite(norm), norm, np.inf), axis=-1)
    return w[np.arange(T), best]


def _newton_step(w: np.ndarray, lam: np.ndarray, v: np.ndarray, h: np.ndarray, q: float,
                 forward: np.ndarray) -> np.ndarray:
    """(N, 5): Newton's step of (w, λ1, λ2) on the Lagrange conditions of :func:`torso_offset`.

    ``w``, ``v`` (thorax - pelvis), ``h`` (head - thorax), ``forward``: (N, 3); ``lam``: (N, 2).
    """
    g, n = _torso_constraint(w, v, q, forward)
    hessian = _torso_hessian(w, v, q, forward)
    s = w - h
    residual = np.concatenate([w - lam[:, :1] * n - lam[:, 1:] * s, g[:, None],
                               (np.sum(s * s, -1, keepdims=True) - HEAD_LENGTH_M**2) / 2],
                              axis=-1)
    jacobian = np.zeros((len(w), 5, 5))
    jacobian[:, :3, :3] = ((1.0 - lam[:, 1, None, None]) * np.eye(3)
                           - lam[:, 0, None, None] * hessian)
    jacobian[:, :3, 3], jacobian[:, :3, 4] = -n, -s
    jacobian[:, 3, :3], jacobian[:, 4, :3] = n, s
    return _solve(jacobian, -residual)


def _lagrangian_curvature(w: np.ndarray, lam: np.ndarray, v: np.ndarray, h: np.ndarray, q: float,
                          forward: np.ndarray) -> np.ndarray:
    """(T,): the Lagrangian's curvature along the curve of solutions at ``w``.

    Its second derivative times the squared tangent length: positive at a minimum of
    :func:`torso_offset`.
    """
    _, n = _torso_constraint(w, v, q, forward)
    tangent = np.cross(n, w - h)
    return (np.sum(tangent**2, -1) * (1.0 - lam[:, 1])
            - lam[:, 0] * np.einsum("ti,tij,tj->t", tangent,
                                    _torso_hessian(w, v, q, forward), tangent))


def torso_offset(pelvis: np.ndarray, thorax: np.ndarray, head: np.ndarray, torso_radius: float,
                 forward: np.ndarray, tol: float = 1e-13, max_iterations: int = 20
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Where the official construction puts TRXO for a 15-joint pose: ``thorax + w`` (§12).

    The official torso (§5.4) has two end points whose midpoint is the thorax joint:
    torsoProximal, ``L1 = |TRXO - PELO|`` from torsoDistal (= the pelvis joint) along the
    pelvis z axis tilted by ``θ = atan2(r / 2, L1)``, and headProximal = TRXO, 316.103 mm
    (``HEAD_LENGTH_M``) from the head top. For given pelvis ``P``, thorax ``Th`` and head top
    ``Hd``, TRXO = ``Th + w`` and torsoProximal = ``Th - w`` reproduce all three when

    * ``|Th + w - PELO| = |Th - w - P|`` with the pelvis origin ``PELO = P + 50 mm x``, the
      pelvis x axis ``x = -sinθ u + cosθ f``, ``u = unit(Th - w - P)``, ``f`` the unit part of
      ``forward`` orthogonal to ``u``, and
    * ``|Hd - Th - w| = 316.103 mm``.

    Two equations in three unknowns: ``w`` is their minimum-norm solution, as in the spec's
    fixture writer. It is found by Newton's method on the Lagrange conditions of ``min |w|²``
    under the two equations (the first one's Hessian by central differences of its exact
    gradient), started from the nearest of 16 points of the circle where the first equation,
    linearised at ``w = 0``, meets the second, each first moved onto both equations. When the
    head top is too far from the thorax (from about 311 mm, depending on the pose) the sphere of
    the second equation misses the surface of the first and no ``w`` exists: there ``w = 0``
    (thorax exact, torsoProximal = headProximal = ``Th``), as the fixture writer does; so too
    where Newton's method does not reach a minimum within ``max_iterations``.

    The direction of ``w`` is ill-conditioned when the head top lies close to the normal of the
    first equation's surface through the thorax (roughly the torso axis): the circle of
    solutions is then nearly equidistant from the origin, and a few millimetres of the head or
    the thorax turn ``w`` about it.

    Parameters
    ----------
    pelvis, thorax, head : ndarray of shape (T, 3)
        The joints, metres.
    torso_radius : float
        ``r`` (:func:`eetrack.datasets.humaneva.measurements.torso_radius_m`), metres.
    forward : ndarray of shape (T, 3) or (3,)
        The subject's forward direction, which turns the pelvis about the torso; need not be
        unit or orthogonal to the torso.
    tol : float
        Convergence: the largest Newton step of ``w``, metres.
    max_iterations : int

    Returns
    -------
    w : ndarray of shape (T, 3)
        Metres; 0 where ``solved`` is False.
    solved : ndarray of shape (T,) of bool
        False where no solution exists, Newton's method failed or the joints are not finite.
    """
    pelvis, thorax, head = (np.asarray(p, dtype=np.float64) for p in (pelvis, thorax, head))
    if pelvis.ndim != 2 or pelvis.shape[1] != 3 or {thorax.shape, head.shape} != {pelvis.shape}:
        raise ValueError(f"pelvis, thorax and head must have one shape (T, 3), got "
                         f"{pelvis.shape}, {thorax.shape}, {head.shape}")
    forward = np.broadcast_to(np.asarray(forward, dtype=np.float64), thorax.shape)
    forward = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    v, h, q = thorax - pelvis, head - thorax, torso_radius / 2.0
    with np.errstate(invalid="ignore", divide="ignore"):
        w = _start(v, h, q, forward)
        active = np.isfinite(w).all(axis=-1)
        # multipliers of w = λ1 ∇g1 + λ2 (w - h), in the least-squares sense at the start
        basis = np.stack([_torso_constraint(w, v, q, forward)[1], w - h], axis=-1)
        lam = _solve(np.einsum("tji,tjk->tik", basis, basis), np.einsum("tji,tj->ti", basis, w))
        active &= np.isfinite(lam).all(axis=-1)
        converged = np.zeros(len(w), bool)
        for _ in range(max_iterations):
            index = np.flatnonzero(active)
            if not index.size:
                break
            step = _newton_step(w[index], lam[index], v[index], h[index], q, forward[index])
            w[index], lam[index] = w[index] + step[:, :3], lam[index] + step[:, 3:]
            done = np.abs(step[:, :3]).max(axis=-1) < tol
            converged[index[done]] = True
            active[index[done | ~np.isfinite(step).all(axis=-1)]] = False
        # a minimum, not the farthest point: the Lagrangian curves upwards along the curve
        curvature = _lagrangian_curvature(w, lam, v, h, q, forward)
    solved = converged & (curvature > 0)
    w[~solved] = 0.0
    return w, solved


def endpoints_from_joints(joints: np.ndarray, torso_radius: float) -> np.ndarray:
    """The 20 end points of a 15-joint pose, as the official construction makes them (§5.4).

    The inverse of :func:`joints_from_endpoints` that the spec's fixture writer uses (§12):

    * torsoProximal = ``thorax - w`` and headProximal (TRXO) = ``thorax + w``, with ``w`` of
      :func:`torso_offset` for the pose's pelvis, thorax and head and the pose's own forward
      direction (the horizontal normal of its hip line,
      :func:`eetrack.geometry.limbs.heading_yaw`): the official construction cannot put TRXO at
      the thorax unless the head top is 316.103 mm from it, so the two points lie ``2|w|``
      apart (about 140 mm for a head top 300 mm above the thorax). Where no ``w`` exists (a
      head top farther than about 311 mm, depending on the pose), both are at the thorax;
    * every other end point at its joint; the elbows' and knees' two end points are one point
      in the official construction whenever the segment's z axis runs along the bone (§5.4: the
      arm tilt φ moves both elbow ends together), so a 15-joint pose puts both at the joint.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        Metres.
    torso_radius : float
        The subject's ``r`` (:attr:`eetrack.datasets.humaneva.trial.HumanEvaTrial.torso_radius`),
        metres.

    Returns
    -------
    ndarray of shape (T, 20, 3)
        Metres, :data:`ENDPOINT_NAMES` order.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINT_NAMES), 3):
        raise ValueError(f"joints must have shape (T, 15, 3), got {joints.shape}")
    out = np.empty((joints.shape[0], len(ENDPOINT_NAMES), 3))
    for j, ends in enumerate(JOINT_ENDPOINTS.values()):
        out[:, [_E[e] for e in ends]] = joints[:, j:j + 1]
    yaw = heading_yaw(joints)
    forward = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    pelvis, thorax, head = (joints[:, JOINT_NAMES.index(n)] for n in ("pelvis", "thorax", "head"))
    w, _ = torso_offset(pelvis, thorax, head, torso_radius, forward)
    out[:, _E["torsoProximal"]] = thorax - w
    out[:, _E["headProximal"]] = thorax + w
    return out


def _check_endpoints(value, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=np.float64)
    if value.ndim != 3 or value.shape[1:] != (len(ENDPOINT_NAMES), 3):
        raise ValueError(f"{name} must have shape (T, 20, 3), got {value.shape}")
    return value


def _official_distances(estimate: np.ndarray, truth: np.ndarray, relative: bool
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Per-term distances (T, n_terms) mm and which terms count (the official ``any`` test)."""
    estimate = _check_endpoints(estimate, "estimate")
    truth = _check_endpoints(truth, "truth")
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate {estimate.shape} and truth {truth.shape} differ in shape")
    if relative:
        origin = _E["torsoDistal"]
        estimate = estimate - estimate[:, origin:origin + 1]
        truth = truth - truth[:, origin:origin + 1]
    distance = 1000.0 * np.linalg.norm(estimate - truth, axis=-1)  # (T, 20)
    terms, keep = [], []
    for ends in (_RELATIVE_TERMS if relative else JOINT_ENDPOINTS).values():
        d = distance[:, [_E[e] for e in ends]]
        terms.append(d.mean(axis=1))
        keep.append(np.ones(len(d), bool) if len(ends) == 1 else np.any(d != 0.0, axis=1))
    return np.stack(terms, axis=1), np.stack(keep, axis=1)


def official_terms_mm(estimate: np.ndarray, truth: np.ndarray, relative: bool = False
                      ) -> np.ndarray:
    """The terms of HumanEva's official error, one column per term (§7).

    Column j is the term of joint j of :data:`JOINT_ENDPOINTS` (with ``relative``: the same
    joints without the pelvis, with ``error_rel``'s thorax and head end points). A term is the
    distance of one end point or, for the thorax, elbows and knees, the mean of the *distances*
    of two end points; the thorax's two (torsoProximal and headProximal) are different points of
    the ground truth, so its term is not the distance to their midpoint, the thorax joint.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 20, 3)
        End points in metres, :data:`ENDPOINT_NAMES` order (see :func:`endpoints_from_joints`).
    relative : bool

    Returns
    -------
    ndarray of shape (T, 15), or (T, 14) with ``relative``
        Millimetres; NaN where the official code drops the term (both distances exactly 0).
    """
    terms, keep = _official_distances(estimate, truth, relative)
    return np.where(keep, terms, np.nan)


def official_error_mm(estimate: np.ndarray, truth: np.ndarray, relative: bool = False
                      ) -> np.ndarray:
    """HumanEva's official per-frame error (``@body_pose/error.m`` / ``error_rel.m``, §7).

    The mean of 15 terms (:func:`official_terms_mm`), one per joint: the distance of the joint's
    end point, or for the thorax, elbows and knees the mean of the *distances* of its two end
    points; a two-point term whose distances are both exactly 0 is dropped (the official ``any``
    test). With ``relative`` every point is taken relative to its pose's torsoDistal, the pelvis
    term is left out and, as in ``error_rel``, the thorax term pairs torsoProximal with
    headDistal and the head term uses headProximal.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 20, 3)
        End points in metres, :data:`ENDPOINT_NAMES` order (see :func:`endpoints_from_joints`).
    relative : bool

    Returns
    -------
    ndarray of shape (T,)
        Millimetres.
    """
    terms, keep = _official_distances(estimate, truth, relative)
    return np.where(keep, terms, 0.0).sum(axis=1) / keep.sum(axis=1)
