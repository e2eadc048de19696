"""The tests' QEMU command node: ``pil.qemu_node``, shared with ``busr firmware run --qemu``."""

from pil.qemu_node import TIM3_CCR1, TIM4_CCR1, QemuNode, raise_priority, symbol

__all__ = ["TIM3_CCR1", "TIM4_CCR1", "QemuNode", "raise_priority", "symbol"]
