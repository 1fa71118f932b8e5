$schema: "http://json-schema.org/draft-07/schema#"
description: >
  vprscale experiment configuration. Holds the experiment (datasets, methods, parameters), not
  runtime settings (threads, memory, cluster options go on the command line or in a profile).
  Relative paths are relative to the directory snakemake runs in (the repository root).
type: object
additionalProperties: false
required: [datasets]
properties:
  datasets:
    description: Benchmarks to evaluate, by a name of your choice (used in result paths).
    type: object
    minProperties: 1
    propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
    additionalProperties: {$ref: "#/definitions/dataset"}
  webcams:
    description: >
      AMOS-style webcam archives (one folder per camera) for the curation and training stages.
    type: object
    default: {}
    propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
    additionalProperties: {$ref: "#/definitions/webcam_archive"}
  methods:
    description: Place recognition methods to run on every pair of every dataset.
    type: array
    minItems: 1
    uniqueItems: true
    items: {enum: [seqslam, sad]}
    default: [seqslam, sad]
  seqslam:
    description: SeqSLAM / SAD parameters (Milford & Wyeth 2012; OpenSeqSLAM defaults).
    type: object
    additionalProperties: false
    default: {}
    properties:
      image_size:
        description: Width and height of the downsampled grayscale image.
        type: array
        items: {type: integer, minimum: 1}
        minItems: 2
        maxItems: 2
        default: [64, 32]
      patch_size: {description: Side of the patch normalisation patches (pixels)., type: integer, minimum: 1, default: 8}
      enhance_window: {description: Reference window of the local contrast enhancement (frames)., type: integer, minimum: 1, default: 10}
      sequence_length: {description: Sequence length ds (frames; made even)., type: integer, minimum: 1, default: 10}
      v_min: {description: Lowest trajectory velocity (reference frames per query frame)., type: number, exclusiveMinimum: 0, default: 0.8}
      v_max: {description: Highest trajectory velocity., type: number, exclusiveMinimum: 0, default: 1.2}
      v_step: {description: Velocity step., type: number, exclusiveMinimum: 0, default: 0.1}
      match_window: {description: Window around the best match excluded when finding the second best (frames)., type: integer, minimum: 0, default: 10}
  matching:
    description: How descriptors are compared.
    type: object
    additionalProperties: false
    default: {}
    properties:
      mode:
        description: >
          full = the whole (queries x references) similarity matrix, computed in chunks;
          topk = exact top-K retrieval with faiss (no full matrix), for large databases.
          SeqSLAM always needs the full difference matrix.
        enum: [full, topk]
        default: full
      k: {description: Number of references kept per query in topk mode., type: integer, minimum: 1, default: 100}
      chunk_size: {description: Query rows per block when computing a full matrix (bounds memory)., type: integer, minimum: 1, default: 1024}
  evaluation:
    description: Metrics settings.
    type: object
    additionalProperties: false
    default: {}
    properties:
      recall_ks:
        description: K values for Recall@K.
        type: array
        items: {type: integer, minimum: 1}
        minItems: 1
        default: [1, 5, 10]
definitions:
  dataset:
    type: object
    additionalProperties: false
    required: [kind]
    properties:
      kind:
        description: >
          Registry entry (vprscale.datasets.registry): gardens_point, nordland, st_lucia, eynsham,
          synthetic_route (generated offline), or folder (everything from this config).
        enum: [gardens_point, nordland, st_lucia, eynsham, synthetic_route, folder]
      root:
        description: >
          Existing local folder with the dataset in the registry layout. Without it the workflow
          generates (synthetic_route) or downloads (where a download exists) into
          resources/datasets/<name>.
        type: [string, "null"]
        default: null
      generate: {$ref: "#/definitions/route_generator"}
      traverses:
        description: Override the registry's traverses; name -> {path, pattern, positions}.
        type: object
        minProperties: 1
        additionalProperties:
          type: object
          additionalProperties: false
          properties:
            path: {description: Folder relative to root (default the traverse name)., type: string}
            pattern: {description: Glob of the image files in that folder., type: string, default: "*"}
            positions: {description: CSV of x_m,y_m per frame, relative to root., type: [string, "null"]}
      ground_truth:
        description: Override the registry's ground truth.
        type: object
        additionalProperties: false
        properties:
          type: {enum: [frame_aligned, positions, correspondence]}
          tolerance: {description: "frame_aligned: +-k frames count as the same place.", type: integer, minimum: 0}
          align:
            description: >
              frame_aligned: how frames of two traverses are paired. index = frame i is frame i
              (the traverses must have the same number of frames, else the run stops); name = the
              frames with the same file name (without suffix) are the same place, the Nordland
              convention (frames missing from one traverse have no match and are reported).
              Default: the registry's (name for nordland, index otherwise).
            enum: [index, name]
          soft_tolerance: {description: "frame_aligned: soft band, ignored in evaluation.", type: [integer, "null"], minimum: 0}
          threshold_m: {description: "positions: distance threshold in metres.", type: number, exclusiveMinimum: 0}
          soft_threshold_m: {description: "positions: soft threshold in metres.", type: [number, "null"], exclusiveMinimum: 0}
          file: {description: "correspondence: .csv (query,reference) or .npz (GThard, GTsoft), relative to root; may use {reference} and {query}.", type: string}
      pairs:
        description: (reference, query) traverse pairs; default the registry's (the paper's).
        type: array
        minItems: 1
        items:
          type: object
          additionalProperties: false
          required: [reference, query]
          properties:
            reference: {type: string}
            query: {type: string}
  webcam_archive:
    type: object
    additionalProperties: false
    required: [kind]
    properties:
      kind:
        description: synthetic_webcams (generated offline) or amos (a local folder).
        enum: [synthetic_webcams, amos]
      root: {description: Existing local folder (required for amos)., type: [string, "null"], default: null}
      generate: {$ref: "#/definitions/webcam_generator"}
  image_size:
    description: Width and height in pixels, each at least 16.
    type: array
    items: {type: integer, minimum: 16}
    minItems: 2
    maxItems: 2
  route_generator:
    description: >
      Generator settings for synthetic_route (vprscale.synthetic.routes.DEFAULT_ROUTE_CONF);
      a key left out takes that default.
    type: object
    additionalProperties: false
    properties:
      seed: {description: Random seed (same seed = byte-identical images)., type: integer, minimum: 0, default: 0}
      n_frames: {description: Frames per traverse., type: integer, minimum: 1, default: 150}
      frame_spacing_m: {description: Metres travelled between frames., type: number, exclusiveMinimum: 0, default: 3.0}
      image_size: {$ref: "#/definitions/image_size", default: [256, 192]}
      traverses:
        description: >
          Traverse name -> rendering condition and sideways camera offset; replaces the default
          set (day, day_repeat, dusk, night, winter, fog, day_shifted) as a whole. The first
          traverse is the default reference.
        type: object
        minProperties: 1
        propertyNames: {pattern: "^[A-Za-z0-9_-]+$"}
        additionalProperties:
          type: object
          additionalProperties: false
          required: [condition]
          properties:
            condition: {description: Rendering condition., enum: [day, dusk, night, winter, fog, rain]}
            lateral_offset_m: {description: Sideways camera shift in metres (positive = right)., type: number, default: 0.0}
  webcam_generator:
    description: >
      Generator settings for synthetic_webcams (vprscale.synthetic.webcams.DEFAULT_WEBCAM_CONF);
      a key left out takes that default.
    type: object
    additionalProperties: false
    properties:
      seed: {description: Random seed., type: integer, minimum: 0, default: 0}
      n_cameras: {description: Cameras (one camera = one place = one class)., type: integer, minimum: 1, default: 16}
      images_per_camera: {description: Images per camera., type: integer, minimum: 1, default: 40}
      image_size: {$ref: "#/definitions/image_size", default: [256, 192]}
      months:
        description: Capture months, YYYY-MM (SPED used February and August 2014).
        type: array
        minItems: 1
        items: {type: string, pattern: "^[0-9]{4}-(0[1-9]|1[0-2])$"}
        default: ["2014-02", "2014-08"]
      black_fraction: {description: Share of pitch-black frames (for curation to remove)., type: number, minimum: 0, maximum: 1, default: 0.05}
      corrupt_fraction: {description: Share of truncated or garbage files., type: number, minimum: 0, maximum: 1, default: 0.04}
      jpeg_quality: {description: JPEG quality of the written images., type: integer, minimum: 1, maximum: 100, default: 90}
