# vprscale default configuration: runs offline, on data the workflow generates itself.
# Every key is described in workflow/schemas/config.schema.yaml; config/README.md explains the knobs.
# Runtime settings (cores, memory, cluster) do not belong here: pass them on the command line.

datasets:
  synthetic:                      # a name of your choice; it appears in result paths and tables
    kind: synthetic_route         # generated offline into resources/datasets/synthetic/
    generate:                     # generator settings (vprscale.synthetic.routes.DEFAULT_ROUTE_CONF)
      seed: 0                     # same seed -> identical images
      n_frames: 150               # frames per traverse
      frame_spacing_m: 3.0        # metres travelled between frames
      image_size: [256, 192]      # width, height
      traverses:                  # name -> rendering condition and sideways camera shift
        day: {condition: day, lateral_offset_m: 0.0}            # the reference (first traverse)
        day_repeat: {condition: day, lateral_offset_m: 0.0}     # same conditions, other transients
        dusk: {condition: dusk, lateral_offset_m: 0.0}
        night: {condition: night, lateral_offset_m: 0.0}
        winter: {condition: winter, lateral_offset_m: 0.0}
        fog: {condition: fog, lateral_offset_m: 0.0}
        day_shifted: {condition: day, lateral_offset_m: 2.5}    # viewpoint change
    ground_truth:
      type: frame_aligned         # frame i is the same place in every traverse
      tolerance: 2                # +-2 frames count as a correct match (VPR-Bench convention)
      align: index                # pair frame i with frame i (equal frame counts are checked)
    # pairs: default = every traverse (query) against the first one (reference)

webcams:
  synthetic_amos:                 # AMOS-style archive for the curation and training stages
    kind: synthetic_webcams       # generated offline into resources/webcams/synthetic_amos/
    generate:
      seed: 0
      n_cameras: 16               # one camera = one place = one class
      images_per_camera: 40
      image_size: [256, 192]
      months: ["2014-02", "2014-08"]   # like SPED: February and August 2014
      black_fraction: 0.05        # pitch-black frames for curation to remove
      corrupt_fraction: 0.04      # truncated or garbage files for curation to remove

methods: [seqslam, sad]           # classical baselines run on every pair

seqslam:                          # OpenSeqSLAM defaults (Milford & Wyeth, ICRA 2012)
  image_size: [64, 32]            # width, height of the downsampled grey image
  patch_size: 8                   # patch normalisation side (pixels)
  enhance_window: 10              # local contrast enhancement window (reference frames)
  sequence_length: 10             # ds: query frames per sequence
  v_min: 0.8                      # trajectory velocities searched (reference frames per query frame)
  v_max: 1.2
  v_step: 0.1
  match_window: 10                # frames around the best match excluded for the second best

matching:
  mode: full                      # full similarity matrix (chunked), or topk (faiss retrieval)
  k: 100                          # references kept per query in topk mode
  chunk_size: 1024                # query rows per block (bounds memory)

evaluation:
  recall_ks: [1, 5, 10]           # Recall@K values
