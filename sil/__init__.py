"""Software-in-the-loop: the generated C, built with cffi, against the Python reference."""
