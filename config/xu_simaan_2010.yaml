# Three-segment continuum robot of Xu & Simaan, IEEE T-RO 2010, Table II.
#
# How the OCR of Table II was read:
# - D_2 = D_2i "0.633 5mm" is read as 0.635 mm (a standard NiTi tube size;
#   d_2 = 0.508 mm, the matching inner diameter).
# - D_3 = D_3i "0.4 5mm" with d_3 = 0: the stray "5mm" belongs to the column
#   rule of the OCR; read, as the design notes do, as a 0.4 mm solid rod.
# - theta_1c, theta_3c printed as "theta_1a", "theta_3a" are the correction
#   angles theta_tc of (25): 7.2, 7.3 and 12.7 degrees (stored in radians).
# - kappa_t = 1.076, 1.075, 1.132 as printed.
# Corrections (25) are applied as read in docs/conventions.md:
#   L_ti = L_t - r cos(delta_ti) (kappa_t phi_t - theta_tc), phi_t = pi/2 - theta_tL.
# Stiffness: the paper's energy (14) counts each segment's own backbones in
#   that segment (nested_backbone_energy: false, the default here; segment 1
#   E I = 3.50e-3 N m^2); the Cosserat model's sections count every backbone
#   crossing the segment (4.98e-3 N m^2). nested_backbone_energy: true makes the
#   constant-curvature energy count them too (one physical stiffness).
# Assumptions: gravity is ignored (zero vector) and the mass per length is 0,
# as the paper's experiments with light NiTi backbones allow; set gravity in
# {b1} and mass_per_length to include it.
name: xu_simaan_2010
backbone_radius: 0.003          # r [m]
youngs_modulus: 62.0e9          # E [Pa], every backbone
gravity: [0.0, 0.0, 0.0]        # in {b1} [m/s^2]; zeros: ignored
segments:
  - length: 0.050
    primary:   {outer_diameter: 0.000889, inner_diameter: 0.000762}
    secondary: {outer_diameter: 0.000889, inner_diameter: 0.000762}
    mass_per_length: 0.0
    kappa: 1.076
    theta_c: 0.12566370614359174   # 7.2 deg
  - length: 0.040
    primary:   {outer_diameter: 0.000635, inner_diameter: 0.000508}
    secondary: {outer_diameter: 0.000635, inner_diameter: 0.000508}
    mass_per_length: 0.0
    kappa: 1.075
    theta_c: 0.12740903539558604   # 7.3 deg
  - length: 0.030
    primary:   {outer_diameter: 0.000400, inner_diameter: 0.0}
    secondary: {outer_diameter: 0.000400, inner_diameter: 0.0}
    mass_per_length: 0.0
    kappa: 1.132
    theta_c: 0.22165681500327983   # 12.7 deg
