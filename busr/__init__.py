"""busr: VS-C-POV-ADRC formation control for biomimetic underwater spherical robots."""

__version__ = "0.1.0"
