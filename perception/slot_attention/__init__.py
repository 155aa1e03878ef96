"""Slot Attention: the attention module, the auto-encoder trained on pixel reconstruction, and the slot order over time."""

from perception.slot_attention.attention import SlotAttention, SlotAttentionOutput
from perception.slot_attention.autoencoder import SlotAttentionAutoEncoder
from perception.slot_attention.slot_order import order_like

__all__ = ["SlotAttention", "SlotAttentionAutoEncoder", "SlotAttentionOutput", "order_like"]
