"""bodyx generator: PyBullet stereo datasets of a robot looking at itself and at a changing world."""

__version__ = "0.1.0"
