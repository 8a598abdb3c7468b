# Material palette of a Connex-class PolyJet printer (Stratasys Connex350 with the two base
# materials the paper uses, TangoPlus and VeroBlackPlus, and eight digital-material blends).
# Read by pneu_ros.fabricate.palette.load_palette; every frame group's Young's modulus is
# quantized to the nearest entry in log E (paper Sec. 6).
#
# Figures are APPROXIMATE. Shore hardness: the nominal grades of Stratasys' digital-material
# (FLX98xx-DM) selection for TangoPlus/Vero. Young's modulus of the Shore A grades: Gent's
# relation E[MPa] = 0.0981 (56 + 7.62336 S) / (0.137505 (254 - 2.54 S)) applied to the nominal
# Shore A value S (Gent 1958, as used for elastomers; it overestimates above about Shore A 90).
# The rigid end: VeroBlackPlus (RGD875) datasheet tensile modulus 2000-3000 MPa, mid value.
# The Shore D blend: order of magnitude only, between the two ends. The paper takes its
# figures from Bartlett et al. 2015 (Science 349:161), who measured moduli spanning about three
# orders of magnitude (below 1 MPa for the Tango side to about 1 GPa for the rigid side); the
# values below are not copied from that paper. Measure your own printer's materials and edit.
# Poisson ratio: nearly incompressible elastomers 0.49 for the soft grades; 0.40 rigid-side.
#
# Strength (issue 17): tensile_strength (Pa) and elongation_at_break (a fraction: 2.0 is 200 %)
# are APPROXIMATE figures of a tensile test to break, from the data-sheet ranges named in each
# strength_note; the blends' figures vary with the printer and the print orientation. The
# strength report compares the elongation with the simulated largest principal stretch, and the
# true stress at break, tensile_strength x (1 + elongation_at_break) (a data sheet's strength is
# force over the original section, which a pull by 3 shrinks to a third), with the largest
# principal Cauchy stress. Measure your own printer's parts and edit; 0 means unknown (not checked).
#
# Units: youngs_modulus in Pa; shore is a label only. Order: softest first. `role` marks the
# two base materials (exactly one soft_base and one rigid_base). `color` is RGB 0..1 for the
# 3MF and pictures.
materials:
  - name: TangoPlus
    shore: A27
    youngs_modulus: 1.01e6
    poisson_ratio: 0.49
    role: soft_base
    color: [0.93, 0.86, 0.62]
    note: "approximate, from Gent's relation at Shore A 27 (Stratasys TangoPlus FLX930 datasheet: Shore A 26-28)"
    tensile_strength: 1.00e+06
    elongation_at_break: 2.0
    strength_note: "approximate, Stratasys TangoPlus FLX930 data sheet: tensile strength 0.8-1.5 MPa, elongation at break 170-220 %; mid values"
  - name: FLX9840-DM
    shore: A40
    youngs_modulus: 1.69e6
    poisson_ratio: 0.49
    role: blend
    color: [0.95, 0.74, 0.45]
    note: "approximate, from Gent's relation at Shore A 40 (Stratasys digital-material grade)"
    tensile_strength: 1.50e+06
    elongation_at_break: 1.2
    strength_note: "approximate, Stratasys digital-material data sheet, FLX9840-DM: about 1.3-1.8 MPa and 110-130 %"
  - name: FLX9850-DM
    shore: A50
    youngs_modulus: 2.46e6
    poisson_ratio: 0.49
    role: blend
    color: [0.95, 0.62, 0.35]
    note: "approximate, from Gent's relation at Shore A 50 (Stratasys digital-material grade)"
    tensile_strength: 2.50e+06
    elongation_at_break: 0.8
    strength_note: "approximate, Stratasys digital-material data sheet, FLX9850-DM: about 2-3 MPa and 75-85 %"
  - name: FLX9860-DM
    shore: A60
    youngs_modulus: 3.61e6
    poisson_ratio: 0.49
    role: blend
    color: [0.90, 0.48, 0.28]
    note: "approximate, from Gent's relation at Shore A 60 (Stratasys digital-material grade)"
    tensile_strength: 3.00e+06
    elongation_at_break: 0.5
    strength_note: "approximate, Stratasys digital-material data sheet, FLX9860-DM: about 2.5-3.5 MPa and 45-55 %"
  - name: FLX9870-DM
    shore: A70
    youngs_modulus: 5.52e6
    poisson_ratio: 0.49
    role: blend
    color: [0.82, 0.35, 0.25]
    note: "approximate, from Gent's relation at Shore A 70 (Stratasys digital-material grade)"
    tensile_strength: 4.20e+06
    elongation_at_break: 0.45
    strength_note: "approximate, Stratasys digital-material data sheet, FLX9870-DM: about 3.5-5 MPa and 40-50 %"
  - name: FLX9885-DM
    shore: A85
    youngs_modulus: 1.32e7
    poisson_ratio: 0.49
    role: blend
    color: [0.70, 0.24, 0.26]
    note: "approximate, from Gent's relation at Shore A 85 (Stratasys digital-material grade)"
    tensile_strength: 6.50e+06
    elongation_at_break: 0.4
    strength_note: "approximate, Stratasys digital-material data sheet, FLX9885-DM: order of 5-8 MPa and 35-45 %"
  - name: FLX9895-DM
    shore: A95
    youngs_modulus: 4.38e7
    poisson_ratio: 0.48
    role: blend
    color: [0.55, 0.17, 0.30]
    note: "approximate, from Gent's relation at Shore A 95, where the relation overestimates (Stratasys digital-material grade)"
    tensile_strength: 9.00e+06
    elongation_at_break: 0.4
    strength_note: "approximate, Stratasys digital-material data sheet, FLX9895-DM: about 8.5-10 MPa and 35-45 %"
  - name: DM-ShoreD60
    shore: D60
    youngs_modulus: 1.5e8
    poisson_ratio: 0.45
    role: blend
    color: [0.40, 0.14, 0.33]
    note: "approximate, order of magnitude between the Shore A 95 grade and the rigid blends"
    tensile_strength: 2.00e+07
    elongation_at_break: 0.2
    strength_note: "approximate, order of magnitude between the Shore A 95 grade and the rigid blends"
  - name: DM-ShoreD80
    shore: D80
    youngs_modulus: 8.0e8
    poisson_ratio: 0.42
    role: blend
    color: [0.26, 0.12, 0.30]
    note: "approximate, order of magnitude of a Vero-rich digital ABS-like blend, below the VeroBlackPlus datasheet range"
    tensile_strength: 4.00e+07
    elongation_at_break: 0.15
    strength_note: "approximate, order of magnitude of a Vero-rich digital ABS-like blend"
  - name: VeroBlackPlus
    shore: D85
    youngs_modulus: 2.5e9
    poisson_ratio: 0.40
    role: rigid_base
    color: [0.12, 0.12, 0.14]
    note: "approximate, mid value of the Stratasys VeroBlackPlus RGD875 datasheet tensile modulus 2000-3000 MPa"
    tensile_strength: 5.00e+07
    elongation_at_break: 0.15
    strength_note: "approximate, Stratasys VeroBlackPlus RGD875 data sheet: tensile strength 50-65 MPa, elongation at break 10-25 %; low strength, mid elongation"
