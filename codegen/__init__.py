"""Code generation: the reference blocks of ``busr`` as C99 for a (target, numeric) pair."""

from codegen.generator import GeneratedCode, generate

__all__ = ["GeneratedCode", "generate"]
