# Design pipeline parameters. Every threshold of the paper is here, with the paper's value as the
# default; each section is read into its stage's frozen dataclass (unknown keys are refused).
# Lengths in m, pressures in Pa (gauge), moduli in Pa. Override with `pneu design --set section.key=value`.

fem:
  # Tet element. Not the paper's: "nodal_pressure" (default) is the average-nodal-pressure tet
  # (Bonet & Burton 1998), free of the volumetric locking that makes the paper's "linear" tets
  # far too stiff at the palette's nu = 0.49 (docs/fem.md has the measurements).
  element: nodal_pressure
  # Neo-Hookean tets (paper eq. 1): "paper" uses lambda = E/(3(1-2 nu)); "standard" the usual Lame lambda.
  lame: paper
  # nu where a caller gives none (pneu simulate): the soft palette materials' value.
  poisson_ratio: 0.49
  # Newton on E_elas - sum p_i V_i: relative force residual tolerance and iteration budget.
  newton_tolerance: 1.0e-8
  max_newton_iterations: 50
  # Positive-definite fix: "identity" adds tau*I (paper, Nocedal & Wright 3.3); "project" clamps per-tet eigenvalues first.
  pd_strategy: identity
  # The shift tau of that fix: its first value, its growth per attempt, and the attempts.
  shift_initial: 1.0e-3
  shift_growth: 4.0
  max_shift_attempts: 40
  # Backtracking line search (never inverts a tet): Armijo constant, shrink factor, max halvings.
  armijo: 1.0e-4
  backtrack: 0.5
  max_line_search_steps: 50
  # Not in the paper: a step is also shortened while it shrinks some tet's det F below this
  # fraction of its value (0 = off); keeps Newton from crushing tets far from the solution.
  max_det_shrink: 0.25
  # Load steps of a forward solve from rest, and rounds of untangling a first guess that inverts tets.
  load_steps: 1
  untangle_rounds: 6

surface:
  # Not in the paper: the working surface the design simulates on (pneu_ros/mesh/remesh.py).
  # A user's surface with more vertices than this, or with more than max_bad_share of its
  # triangles above max_aspect_ratio (longest edge / shortest altitude), is remeshed
  # isotropically (pymeshlab) and the targets carried across by barycentric mapping.
  max_vertices: 12000
  max_aspect_ratio: 20.0
  max_bad_share: 0.01
  # > 0: always remesh to this edge length (m); 0: automatic, as above.
  edge_length: 0.0
  # How far the working surface may lie from the user's (m; the printer's resolution): the edge
  # is shortened by refine_factor (at most max_refinements times, within max_vertices, and within
  # 1.5x the input's count for a surface remeshed for its slivers only) until it does.
  max_deviation: 1.0e-4
  refine_factor: 0.75
  max_refinements: 4
  # Iterations of the isotropic remeshing.
  iterations: 6
  # An edge whose faces meet at more than this dihedral angle (degrees) is a crease the remesh
  # keeps. 30 brings the corpus's eared head to 0.078 mm from its input (0.126 mm at 60), but
  # changes its always-rigid region (docs/input.md, "Working surface"); 60 stays the default.
  feature_angle_deg: 60.0

chambers:
  # Paper Sec. 4.2 rigid regions: region growing merges when ||F_l - F_m||_F^2 <= this.
  gradient_threshold: 0.03
  # r_thres: a cluster is rigid when max(|1/sigma_min - 1|, |sigma_max - 1|) of its mean F <= this.
  rigid_threshold: 0.01
  # V_r below which a chamber candidate merges into its largest neighbour.
  merge_ratio: 0.02
  # Relative volume gain above which a cluster "gains volume" (paper: > 0; the tolerance keeps
  # discretization noise of a volume-preserving target, e.g. the pure twist, from counting).
  min_volume_gain: 0.01
  # Not in the paper: a descriptor entry is 1 only when the tet's relative gain at that target
  # exceeds this and beats every other target's by this (else near-equal gains give noise clusters).
  descriptor_margin: 0.02
  # Violated facets: principal Green strain directions differing by more than this (degrees).
  max_strain_angle_deg: 20.0
  # Refuse when violated facets cover more than this share of the surface area.
  max_violated_share: 0.2
  # Not in the paper: below this lambda_1 - lambda_2 a facet has no principal direction.
  strain_anisotropy_tolerance: 0.001
  # Anchored vertices: moved by no target more than this times the bounding-box diagonal.
  anchor_tolerance: 1.0e-6
  # Safe wall thickness between chambers and to the outer surface (m).
  wall_thickness: 0.006
  # Softest material of the boundary-driven deformation (Pa); the shapes do not depend on it.
  softest_youngs_modulus: 1.0e+6
  poisson_ratio: 0.45
  # Tet element of this geometric deformation: linear, not fem.element. With the nodal-pressure
  # element Newton does not converge on volume-gaining targets (3 of the 8 scenes at --coarse).
  element: linear
  # Relative force residual of the boundary-driven Newton solve.
  fem_tolerance: 1.0e-6
  # TetGen volume bound (m^3); 0 = quality meshing only, or the bound of max_tet_edge.
  max_tet_volume: 0.0
  # Not in the paper: with two or more targets, tets no larger than a regular tet of this edge
  # (m; relaxed to about max_tets tets at most). 4.5e-3 gives mirror-symmetric targets chambers
  # of equal size, but moves the always-rigid region: one corpus shape then misses. 0 = off.
  max_tet_edge: 0.0
  max_tets: 60000
  # Chamber surface reconstruction (m): indicator grid spacing, Gaussian sigma, extra wall margin
  # kept by the grid cut, target edge length after decimation.
  grid_spacing: 0.0008
  smoothing_sigma: 0.001
  thickness_margin: 0.0006
  target_edge_length: 0.0015
  # Largest share of the chamber surface's triangles that decimation removes, and the smoothing
  # rounds after it (relaxation, then Taubin).
  max_decimation: 0.6
  relaxation_iterations: 3
  taubin_iterations: 10
  # Laplacian-deformation thickness refinement rounds (paper Sec. 4.2 steps 1-3).
  max_refinement_iterations: 30
  # Not in the paper: touching chambers that inflate most towards the same target become one
  # (they would share one pressure schedule; separate control is only needed between targets).
  merge_same_target: true
  # Not in the paper: a connected patch of boundary facets each within rigid_threshold of a
  # rotation, of at least this area (m^2), is rigid even when the greedy clusters grow across
  # its border (a bend's flat end joins the strained sides). 1.44e-4 = (2 x wall_thickness)^2;
  # 0 = the paper's rule only. The bent box of the user corpus: 2.07e-2 -> 9.86e-3.
  rigid_patch_area: 1.44e-4
  # Not in the paper: soft tets (no decisive target) within this distance (m) of a chamber's
  # region, and nearer to it than to any other chamber, give that chamber room. 0 (default) =
  # the chamber's own tets only. 6e-3 gives the corpus's bar bent either way 1.5 and 1.7 cm^3
  # instead of 0.6 and 0.3, the coarse bending cylinder twice its chamber volume, but the heart
  # no better (docs/chambers.md).
  soft_reach: 0.0
  # Random seed of the region growing.
  seed: 0

frame:
  # Paper Sec. 4.3: quad edge length l_e, wireframe thickness r (square strut section), offset of
  # the quad mesh into the wall, strut length over edge length. Fig. 10 sweeps edge_length and thickness.
  edge_length: 6.0e-3
  thickness: 1.0e-3
  offset: 1.5e-3
  strut_length_factor: 0.8
  # Cross field: strain anisotropy |l1-l2|/(|l1|+|l2|) below which directions are smoothed over,
  # and the weight of the strain data against smoothness.
  isotropy_threshold: 0.1
  field_fidelity: 10.0
  # Reported targets (issue 5): mean edge/principal-direction angle <= 15 deg and >= 90 % of
  # edges within +-30 % of edge_length.
  length_tolerance: 0.3
  angle_target_deg: 15.0
  length_share_target: 0.9
  # Minimum gap between the frame and the outer surface or another chamber.
  clearance: 1.0e-3
  # Offsets follow vertex normals averaged this many times over the one-ring (doubled on intersection).
  normal_smoothing_iterations: 5
  # Chamber surfaces are remeshed to this edge length for the frame layer and design mesh (0 = as given).
  surface_edge_length: 2.0e-3
  # When a chamber's frame edges miss the length or angle target at stripe spacing edge_length,
  # spacings edge_length * (1 +- k * step) up to this relative change are tried, nearest first
  # (0 = off); edge lengths are still measured against edge_length.
  spacing_search: 0.2
  spacing_search_step: 0.05

optimize:
  # Base materials (paper Sec. 5.1: two materials with one Poisson ratio, blended per frame group).
  # They equal the printer palette's two base materials (config/materials.yaml: TangoPlus,
  # role soft_base, 1.01e6 Pa; VeroBlackPlus, role rigid_base, 2.5e9 Pa), so a design is printed
  # with the moduli it was optimized for; edit both files together. (Measured on the coarse
  # cylinder-stretch scene: a 50 MPa stiff base limits the reachable shapes, Hausdorff 2.0e-2,
  # a GPa one reaches below 6e-3; benchmarks/README.md, "Optimization and Table 1".)
  # Always-rigid tets use youngs_modulus_stiff, all other non-frame tets youngs_modulus_soft.
  youngs_modulus_soft: 1.01e+6
  youngs_modulus_stiff: 2.5e+9
  # Poisson ratios of the same two materials (config/materials.yaml); a frame group's nu follows
  # its E between them. Not the paper, which uses one nu for all (set both to it for that).
  poisson_ratio_soft: 0.49
  poisson_ratio_stiff: 0.40
  # E(beta): "linear" (1-beta) E_soft + beta E_stiff as in the paper, or "log-linear" E_soft^(1-beta) E_stiff^beta.
  interpolation: linear
  # Weight of the squared elastic energy term (paper: 0.001). The objective is dimensionless:
  # lengths over the rest bounding-box diagonal, vertex areas over the surface area, energy over
  # E_soft times the material volume (see pneu_ros/optimize/problem.py).
  alpha: 0.001
  # Start: every beta 0.5 (paper); pressures start at 0 Pa gauge (one atmosphere absolute).
  initial_beta: 0.5
  # Levenberg-Marquardt stopping: iteration limit, relative decrease of an accepted step,
  # ||J^T r||_inf, and consecutive rejected steps.
  max_iterations: 100
  relative_decrease_tolerance: 1.0e-3
  gradient_tolerance: 1.0e-12
  max_rejections: 12
  # Levenberg-Marquardt damping lambda of the first step.
  initial_damping: 1.0e-3
  # Floor of the Marquardt scaling diag(J^T J), relative to its largest entry.
  damping_floor: 1.0e-4
  # Largest change of a logit t = log(beta / (1 - beta)) per step (beyond it the sigmoid saturates).
  max_logit_step: 4.0
  # Largest change of a scaled pressure p / E_soft per step (0.2: 202 kPa at E_soft 1.01 MPa).
  max_pressure_step: 0.2
  # At p = 0 the rest shape does not depend on beta: the first linearization is taken at this
  # p / E_soft instead (0.1: 101 kPa), and its step accepted only if it lowers the objective
  # (on the first iteration, if no step does, its best step: docs/optimize.md).
  probe_pressure: 0.1
  # Bound on |t| (the paper's sigmoid is unbounded; beyond the bound it is flat and the variable
  # only stalls the iteration): beta within [sigmoid(-11), sigmoid(11)] = [1.67e-5, 1 - 1.67e-5].
  # With the linear law and 2.5 GPa the softest frame group is then 1.052 MPa, within 5 % of
  # E_soft. Measured at the bench's paper size (benchmarks/README.md): 8 (softest 1.85 MPa) misses
  # the bend's Hausdorff, 10 the bend, 12 and 16 the stretch; 11 meets all four frame rows.
  logit_bound: 11.0
  # Upper bound on every designed gauge pressure: "supply" (the default) is the rig's regulated
  # supply, config/calibration.yaml supply_pressure, the one number the valve driver and the
  # simulated rig use too, so that a design asks for nothing the rig cannot give. A number in Pa
  # sets another bound; 0 is none (the paper, which gives no bound).
  max_pressure: supply
  # Newton iterations allowed to a trial step's warm-started equilibrium before it is rejected
  # (at most fem.max_newton_iterations). At 30 the full-space stretch stalled: the equilibria of
  # its longer steps need more, and every rejection raises the damping (benchmarks/README.md).
  trial_newton_iterations: 50
  # Relative force residual of a trial step's equilibrium (the final state uses fem.newton_tolerance).
  trial_newton_tolerance: 1.0e-5
  # Worker processes that solve a design's targets side by side, each with its own factorizations
  # (not in the paper, which ran serially): 0 is one per target up to the cores, for meshes of
  # at least parallel_min_tets tets (a worker takes about a second to start); 1 is all in this
  # process. Two targets of 20,701 tets on two cores: 1.24x faster (benchmarks/README.md).
  target_processes: 0
  parallel_min_tets: 5000
  # Full-space baseline of Sec. 8: k-means clusters of all non-rigid tets (paper: 1862).
  full_space_groups: 1862
  # Random seed of that clustering and of the Hausdorff samples.
  seed: 0
  # Random surface samples per surface (besides its vertices) for the Hausdorff distance.
  hausdorff_samples: 20000
  # The same for the per-iteration log and progress reports.
  progress_hausdorff_samples: 4000
  # Jacobian from the equilibrium's last Newton factorization (one factorization fewer per
  # target and iteration; its error is far below what a Gauss-Newton step needs).
  reuse_newton_factorization: true
  # The palette in the loop (not in the paper, which takes each group's nearest material): after
  # the continuous optimum, snap the groups onto config/materials.yaml in palette_rounds rounds
  # (nearest in log E first) and re-optimize what is still free, at most palette_iterations
  # Levenberg-Marquardt iterations per round. false: fabrication takes the nearest entry.
  palette_aware: true
  palette_rounds: 3
  palette_iterations: 5
  # How a snapped group picks its entry: "nearest" (log E), or "model", the one just below or
  # above it that the Gauss-Newton model prefers with everything else re-optimized (measured
  # worse on the coarse bend: docs/printable.md). Both schedules, all groups at once and
  # palette_rounds rounds, are run and the better kept.
  palette_rounding: nearest
  # Strength report: the factor asked between each material's data-sheet limits (elongation and
  # tensile strength at break, config/materials.yaml) and the largest stretch and Cauchy stress.
  safety_factor: 2.0
  # Strength in the loop (not in the paper, issue 17): the objective penalizes every tet whose
  # largest principal stretch uses more than its material's allowed strain at safety_factor, the
  # smaller of the elongation at break and the stretch at which a uniaxial pull reaches the tensile
  # strength (docs/printable.md). strength_weight is w in sum w (v/V) (u - 1)^2 over those tets (v/V
  # a tet's share of the volume, u the share of its allowed strain used). false: reported only.
  strength_limit: true
  strength_weight: 1.0

fabricate:
  # Air channels (paper Sec. 6: one 2 mm radius channel per chamber, placed by hand there;
  # routed automatically here through stiff material, away from the frame and other chambers).
  channel_radius: 2.0e-3
  # Least material between two cavities (chambers, channels), and chamber to outside.
  min_wall_thickness: 1.0e-3
  # Routing cost per metre: 1 in the stiffest printed material, this in the softest.
  channel_soft_cost: 4.0
  # Routing cost per metre through frame tets (a channel through a strut changes the design).
  channel_frame_cost: 40.0
  # A given port point: outer triangles within this distance are the channel's exits.
  port_radius: 3.0e-3
  # Smoothing rounds of the channel's centre line.
  channel_smoothing_iterations: 10
  # Edges around each polyhedral sphere of the exact channel solid (inscribed: the bore is
  # at least cos(pi / 24) = 99.1% of channel_radius between the polyhedron's vertices).
  channel_segments: 24
  # Split copies of a pinched vertex in a print surface are moved this far apart (STL welds
  # coincident vertices); far below printer resolution.
  split_vertex_separation: 2.0e-6
  # At most this many cut planes in the split plan; 0: one per chamber at most.
  max_cut_planes: 0
  # Random surface samples per surface (besides its vertices) for the Hausdorff distance, and their seed.
  hausdorff_samples: 20000
  seed: 0
  # Simulate the continuous and the quantized (printed) design and compare their Hausdorff.
  simulate: true
  # The quantized simulation keeps soft and always-rigid tets at the design's moduli (it shows
  # what quantizing the frame alone does); this also simulates the printed design, every tet
  # at its palette modulus (differs when optimize's E_soft/E_stiff are not the palette bases').
  simulate_printed: true
  # Resolution of the pictures (dots per inch).
  picture_dpi: 110
