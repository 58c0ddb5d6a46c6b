"""Workspace checks on joint or Cartesian positions (strokes, arcsin domains of eq. 2)."""
from __future__ import annotations

import numpy as np

from birthsim_models.layout import WORKSPACE_MARGIN_NAMES

from .errors import WorkspaceError


def check_joint(lib, q, p=None, what="position") -> None:
    """Raise WorkspaceError if q = (y1, y2) is outside the workspace, naming the bound."""
    q = np.asarray(q, float).reshape(2)
    if not np.all(np.isfinite(q)):
        raise WorkspaceError(f"{what}: joint position {q} is not finite")
    kw = {} if p is None else {"p": p}
    m = lib.workspace_margins(q=q, **kw)
    bad = np.flatnonzero(m < 0)
    if bad.size:
        i = bad[0]
        raise WorkspaceError(f"{what}: q = (y1, y2) = ({q[0]:.4f}, {q[1]:.4f}) m violates "
                             f"{WORKSPACE_MARGIN_NAMES[i]} by {-m[i]:.4g}" + (" m" if i < 2 else ""))


def check_cartesian(lib, pos, p=None, what="position") -> np.ndarray:
    """Raise WorkspaceError if pos = (x_c, y_c) is not reachable; return q = IKM(pos)."""
    pos = np.asarray(pos, float).reshape(2)
    if not np.all(np.isfinite(pos)):
        raise WorkspaceError(f"{what}: Cartesian position {pos} is not finite")
    kw = {} if p is None else {"p": p}
    q = lib.ikm(pos=pos, **kw)
    if not np.all(np.isfinite(q)):
        raise WorkspaceError(f"{what}: (x_c, y_c) = ({pos[0]:.4f}, {pos[1]:.4f}) m has no inverse kinematics (eq. 4)")
    check_joint(lib, q, p, what=f"{what} (x_c, y_c) = ({pos[0]:.4f}, {pos[1]:.4f}) m")
    return q
