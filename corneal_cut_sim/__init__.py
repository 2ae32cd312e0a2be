"""Real-time explicit FE simulation of keratome cutting of a pressurised ovine cornea."""

__version__ = "0.1.0"
