"""Estimators of the reflection sum: the reference R^Delta F_r^T and the seed's approximations."""
