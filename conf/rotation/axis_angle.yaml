# Global rotation output (model.net.rotation): 3 axis-angle numbers added to the prior, supervised by the ℓ2
# on R (the paper). The other choice: rotation=rot6d.
name: axis_angle
