"""Processor-in-the-loop: cross-compiled firmware on emulated targets, compared bit for bit with
the Python reference (``busr firmware build``, ``busr pil``)."""
