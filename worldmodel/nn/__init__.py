"""The networks of the world models (plain PyTorch): grouped layers, masks, the factored DAFT core, the action
binding, the interaction encoder and core, and the baselines."""
