# Intersection-aware loss (L_isec, weight 100): conic distance-field penalty on colliding triangles.
name: enabled
weight: 100.0
