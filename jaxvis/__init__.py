"""jaxvis: SAC, PPO and IPG (+HER, attention, LSTM features) on image-observation robots."""

from jaxvis import envs

__version__ = "0.1.0"

__all__ = ["envs", "__version__"]
