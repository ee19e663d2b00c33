# One-segment continuum robot: segment 1 of Table II (Xu & Simaan 2010),
# ideal model (kappa = 1, theta_c = 0), no gravity. Used for the design
# charts of Fig. 4 and as the smallest example.
name: one_segment
backbone_radius: 0.003
youngs_modulus: 62.0e9
gravity: [0.0, 0.0, 0.0]
segments:
  - length: 0.050
    primary:   {outer_diameter: 0.000889, inner_diameter: 0.000762}
    secondary: {outer_diameter: 0.000889, inner_diameter: 0.000762}
    mass_per_length: 0.0
    kappa: 1.0
    theta_c: 0.0
