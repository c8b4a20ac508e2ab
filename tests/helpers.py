"""The tests' numerical derivative is the project's one (drs_smoother.factors.numerical)."""
from drs_smoother.factors.numerical import numerical_jacobian  # noqa: F401
