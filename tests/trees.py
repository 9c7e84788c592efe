"""Small random trees built directly with lie_opt.Model.build, shared by the tests."""

import numpy as np
from scipy.spatial.transform import Rotation

import lie_opt


def random_tree(parents: list[int], kinds: list[str], seed: int) -> lie_opt.Model:
    """A tree with the given parents and joint kinds: hinges with axes off the frame origin
    (S = (a, p x a)) and slides, random home frames and rotated inertias."""
    rng = np.random.default_rng(seed)
    screws, home, inertias = [], [], []
    for kind in kinds:
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        p = rng.uniform(-0.2, 0.2, size=3)
        screws.append(np.r_[a, np.cross(p, a)] if kind == "revolute" else np.r_[0, 0, 0, a])
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = rng.uniform(-0.4, 0.4, size=3)
        home.append(T)
        s = rng.uniform(0.01, 0.1, size=3)
        R = Rotation.random(random_state=rng).as_matrix()
        Ic = R @ np.diag([s[1] + s[2], s[0] + s[2], s[0] + s[1]]) @ R.T
        G = lie_opt.lie.spatial_inertia(rng.uniform(0.5, 2), rng.uniform(-0.1, 0.1, 3), Ic)
        inertias.append(np.asarray(G))
    return lie_opt.Model.build(parents, kinds, np.array(screws), np.array(home), np.array(inertias))
