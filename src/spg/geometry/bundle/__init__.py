"""The self-calibrating bundle adjustment (§2.2).

Model, problem, normals, datum, layout, provisional values, statistics, result, synthetic networks.
"""
