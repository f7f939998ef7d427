"""A light module-level fake PDMS scorer (worker processes import this module, so it imports nothing heavy)."""


def lateral_scorer(case, poses, version, human_penalty_filter):
    """1 - |lateral end offset| / 10 (NAVSIM frame: y left)."""
    return {"score": max(0.0, 1.0 - abs(float(poses[-1][1])) / 10.0)}
