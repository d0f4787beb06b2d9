# Continuous 6D global rotation (Zhou et al. 2019): 6 outputs made orthonormal (Gram–Schmidt) and composed with
# the prior's rotation; the hand layer is rotated by the matrix itself, and mano_orient becomes the chordal
# distance ‖R̂ − R‖²_F / 6 (≈ the axis-angle mean square for small errors; no wrap at π). docs/model.md.
name: rot6d
