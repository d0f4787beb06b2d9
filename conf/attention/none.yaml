# No attention: the per-hand regressors read the 256-d point features directly.
name: none
