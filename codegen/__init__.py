"""Code generation: the reference blocks of ``busr`` as C99 for a (target, numeric) pair."""

from codegen.generator import GeneratedCode, generate, generate_for

__all__ = ["GeneratedCode", "generate", "generate_for"]
