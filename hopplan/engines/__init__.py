"""Engines other than hopplan's own simulators, for validation (`mujoco`: needs the `validation` extra)."""
