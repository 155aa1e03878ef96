"""Views of trained world models: Rerun recordings (``show``, the training log) and PNG figures."""
