"""Lightning callbacks of walkintent."""

from walkintent.callbacks.export import ExportCallback, load_net_state_dict

__all__ = ["ExportCallback", "load_net_state_dict"]
