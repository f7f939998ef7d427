"""AutoDrive-P3: Perception -> Prediction -> Planning chain-of-thought driving VLM, as a reproducible pipeline."""

__version__ = "0.1.0"
