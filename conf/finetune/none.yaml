# Training from scratch (or from init_from) on the configured data.
name: none
