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
  fractals:
    description: >
      Formula-driven pre-training data (FractalDB-style classes of iterated-function-system
      fractals, Kataoka et al. 2020), generated offline into resources/fractals/<name>/ as a
      curated store; a model trains on it with train_on (weights label fractal-pretrain).
    type: object
    default: {}
    propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
    additionalProperties:
      type: object
      additionalProperties: false
      properties:
        generate: {description: Generator settings (vprscale.synthetic.fractals.DEFAULT_FRACTAL_CONF)., type: object, default: {}}
  curate:
    description: >
      SPED-style curation of every webcam archive (vprscale.deep.curate.DEFAULT_CURATE_CONF): black,
      corrupted, flat and repeated frames removed, months selected, cameras with too few images
      dropped, train/validation split, resized once into results/curated/<archive>/.
    type: object
    default: {}
  train:
    description: >
      Training settings shared by every model with train_on (vprscale.deep.train.DEFAULT_TRAIN_CONF):
      seed, iterations, batch_size, lr, lr_step, gamma, momentum, weight_decay, ... A model's own
      train: entry is merged over these.
    type: object
    default: {}
  models:
    description: >
      Networks to extract features from, by a name of your choice (used in result paths): an
      architecture and where its weights come from (vprscale.deep.models).
    type: object
    default: {}
    propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
    additionalProperties: {$ref: "#/definitions/model"}
  cnn:
    description: >
      The cnn method, per model and layer ("no encoding": a layer's flattened activations).
    type: object
    additionalProperties: false
    default: {}
    properties:
      models:
        description: Models to extract and match (default null = every model of models:).
        type: [array, "null"]
        items: {type: string}
        default: null
      layers:
        description: >
          Layers to extract and match (default null = all of each network's: conv3, conv4, conv5,
          conv6, fc7, fc8 for AMOSNet/HybridNet; conv3, conv4, conv5, fc6, fc7, fc8 for
          CaffeNet/PlaceNet, whose fc6 is the paper's "Conv6" column, and either name selects it).
        type: [array, "null"]
        items: {enum: [conv1, conv2, conv3, conv4, conv5, conv6, fc6, fc7, fc8]}
        default: null
      metric: {description: Similarity of two descriptors., enum: [cosine, l2, l1], default: cosine}
      feature_dtype: {description: Storage dtype of the cached activations., enum: [float32, float16], default: float32}
      batch_size: {description: Images per forward pass when extracting., type: integer, minimum: 1, default: 50}
      channels_last: {description: Run extraction in channels-last memory format (faster on CPU)., type: boolean, default: true}
      encode_chunk: {description: Images per chunk when encoders stream over the cached activations (bounds memory)., type: integer, minimum: 1, default: 256}
  encoders:
    description: >
      Encoders of the cached conv activations (vprscale.encoders.encode, vprscale.encoders), by registered
      name: multiscale (the paper's pyramid max pooling), crosslayer (cross-convolutional-layer
      pooling), holistic (SPoC sum / MAC max pooling), or one of your own registered by its plugin
      file. Each entry holds the encoder's own conf keys (checked against its default_conf) and
      optionally plugin, models and layers. Rows appear in the tables with encoder = the entry's name.
    type: object
    default: {}
    propertyNames: {pattern: "^[A-Za-z0-9_]+$", not: {const: none}}
    additionalProperties:
      type: [object, "null"]
      properties:
        type: {description: "The registered encoder this entry runs (default: the entry's name), so that two settings of one encoder sit side by side, e.g. ms_vprbench: {type: multiscale, cells: vprbench}.", type: string, pattern: "^[A-Za-z0-9_]+$"}
        plugin: {description: A Python file that registers this encoder (relative to the run directory)., type: string}
        models: {description: Models to encode (default every cnn model)., type: array, items: {type: string}}
        layers:
          description: >
            Layer labels (default: the encoder's own, e.g. every conv layer; conv5+conv6 for
            crosslayer). A label whose layers a network does not extract is skipped for it.
          type: array
          items: {type: string, pattern: "^[a-z0-9]+(\\+[a-z0-9]+)*$"}
  sequence:
    description: >
      Sequence matching over descriptor methods (vprscale.match.sequence): SeqSLAM's contrast
      enhancement and trajectory search run on a cnn row's full similarity matrix, reported as
      method cnn+seq with the same network, layer, encoder and weights labels.
    type: object
    additionalProperties: false
    default: {}
    properties:
      runs:
        description: The cnn rows to sequence-match on every pair (model, layer label, encoder).
        type: array
        default: []
        items:
          type: object
          additionalProperties: false
          required: [model, layer, encoder]
          properties:
            model: {type: string}
            layer: {type: string}
            encoder: {type: string}
      conf:
        description: >
          Search parameters over the seqslam: section's (enhance_window, sequence_length, v_min,
          v_max, v_step, match_window).
        type: object
        default: {}
  scaling:
    description: >
      The scaling study (the paper's claim, measured): a trained model's recipe retrained on
      nested subsets of its webcam archive's cameras at one fixed budget (models
      <model>_c<K>, stores <archive>_c<K>; <model>_call on every camera), each evaluated on its
      held-out places and, at the rows given, on every pair; results/tables/scaling.csv/.md
      and results/figures/scaling.png. Empty = no study.
    type: object
    additionalProperties: false
    default: {}
    properties:
      model: {description: The trained model (train_on a webcams archive) whose recipe is rerun., type: string}
      cameras: {description: Camera counts of the subsets (each below the archive's count)., type: array, items: {type: integer, minimum: 2}, default: []}
      seed: {description: Seed of the nested camera subsets., type: integer, minimum: 0, default: 0}
      train: {description: "The fixed budget: train settings over the model's merged train conf (e.g. iterations).", type: object, default: {}}
      rows:
        description: The cnn rows each scaling model is evaluated at on every pair (layer label, encoder).
        type: array
        default: [{layer: conv5, encoder: multiscale}]
        items:
          type: object
          additionalProperties: false
          required: [layer, encoder]
          properties:
            layer: {type: string}
            encoder: {type: string}
  methods:
    description: >
      Place recognition methods to run on every pair of every dataset: seqslam (OpenSeqSLAM
      exactly), seqslam_improved (vprscale's SeqSLAM, its documented departures) and sad (pixels),
      bow and bow_verified (SIFT bag-of-words, then geometric verification), cnn (every model of
      cnn.models at every layer of cnn.layers, and every encoder).
    type: array
    minItems: 1
    uniqueItems: true
    items: {enum: [seqslam, seqslam_improved, sad, bow, bow_verified, cnn]}
    default: [seqslam, seqslam_improved, sad]
  bow:
    description: >
      SIFT bag-of-words settings (vprscale.baselines.bow.DEFAULT_BOW_CONF, checked by merge_bow_conf):
      extractor, rootsift, resize_max, max_keypoints, contrast_threshold, edge_threshold,
      vocabulary_size, max_descriptors, kmeans_niter, seed, verify_top_k, ratio, geometry
      (fundamental | homography), ransac_threshold, ransac_confidence, ransac_max_iters.
    type: object
    default: {}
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
      v_step: {description: "Velocity step of seqslam_improved and cnn+seq (OpenSeqSLAM, i.e. seqslam, steps by 1/sequence_length and ignores it, as its MATLAB code does).", type: number, exclusiveMinimum: 0, default: 0.1}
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
      bootstrap:
        description: >
          Bootstrap resamples of the queries for the confidence intervals of auc, auc_vprbench
          and recall_at_1; 0 = none (the *_ci_low/*_ci_high columns are blank).
        type: integer
        minimum: 0
        default: 1000
      bootstrap_seed:
        description: Seed of the bootstrap resampling (the same seed gives the same intervals).
        type: integer
        minimum: 0
        default: 0
      ci:
        description: Level of the percentile bootstrap intervals.
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: 0.95
  figures:
    description: Settings of the figures (vprscale.eval.layers and the other figure modules).
    type: object
    additionalProperties: false
    default: {}
    properties:
      layers:
        description: >
          The per-layer figure of each dataset (the paper's Figures 7-10,
          results/figures/<dataset>/layers.png and .svg).
        type: object
        additionalProperties: false
        default: {}
        properties:
          encoder:
            description: >
              The encoder of the conv layers' bars (fc layers are always flat, encoder none);
              null = multiscale when it is configured, else none.
            type: [string, "null"]
            default: null
          metric:
            description: The value the bars show.
            enum: [auc, auc_vprbench, recall_at_1]
            default: auc
      similarity:
        description: >
          Each pair's similarity matrices with the ground truth
          (results/figures/<dataset>/<reference>/<query>/similarity.png).
        type: object
        additionalProperties: false
        default: {}
        properties:
          max_side:
            description: Matrices larger than this are shown block-max reduced to it (pixels).
            type: integer
            minimum: 16
            default: 600
      internals:
        description: >
          Each network's conv1 filters and top-activating patches
          (results/figures/models/<model>/filters.png and patches.png).
        type: object
        additionalProperties: false
        default: {}
        properties:
          images:
            description: The traverse whose frames are searched; null = the first pair's reference.
            type: [object, "null"]
            default: null
            additionalProperties: false
            required: [dataset, traverse]
            properties:
              dataset: {type: string}
              traverse: {type: string}
          layers:
            description: Conv layers whose filters get patches (layers a network lacks are skipped).
            type: array
            items: {type: string}
            default: [conv2, conv4, conv5]
          filters_per_layer: {description: Filters shown per layer (the strongest on the pool)., type: integer, minimum: 1, default: 4}
          k: {description: Patches per filter., type: integer, minimum: 1, default: 9}
          max_images: {description: Frames of the traverse searched at most., type: integer, minimum: 1, default: 200}
      heatmaps:
        description: >
          Each pair's feature heat maps (results/figures/<dataset>/<reference>/<query>/heatmaps.png).
        type: object
        additionalProperties: false
        default: {}
        properties:
          layer: {description: The conv layer whose activation energy is shown., type: string, default: conv5}
          queries:
            description: >
              Query frame indices to show (each with its best-matched reference); null = the first
              true match and the first failure of the first trained network at conv5.
            type: [array, "null"]
            items: {type: integer, minimum: 0}
            default: null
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
  model:
    type: object
    additionalProperties: false
    required: [network]
    properties:
      network: {description: Architecture (vprscale.deep.nets.NETWORKS)., enum: [amosnet, hybridnet, caffenet, placenet]}
      seed: {description: Seed of the random initialisation., type: integer, minimum: 0, default: 0}
      seeds:
        description: >
          A random-init control of several seeds (no train_on, init_from or caffemodel): one
          model per seed, the first under this name, the others as <name>_seed<s>; the reader
          tables and figures show their spread (median, min-max), and a trained row is marked
          only where it clears all of them. Replaces seed.
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: integer, minimum: 0}
      init:
        description: >
          Random initialisation: caffe = the prototxt's gaussian fillers (the paper's; slow to
          start from scratch); kaiming = He et al. for the convolutions with the input scaled by
          1/60 (unit variance), the prototxt's fillers for fc layers; learns within a few hundred
          iterations (the offline default).
        enum: [caffe, kaiming]
        default: caffe
      input_size: {description: Side of the (centre or random) crop fed to the network (227 as Caffe)., type: integer, minimum: 67, default: 227}
      num_classes: {description: "Outputs of fc8 when not trained (default: the network's, 2543/1000/205); a trained model has one per class of its store.", type: [integer, "null"], minimum: 1, default: null}
      caffemodel: {description: "Weights from a .caffemodel: a known name (bvlc_reference_caffenet, places205_alexnet; downloaded into resources/weights/) or a local path.", type: [string, "null"], default: null}
      init_from: {description: Another model whose init_layers initialise this one (HybridNet's conv1-5 from CaffeNet)., type: [string, "null"], default: null}
      init_layers: {description: Layers copied from init_from., type: array, items: {type: string}, default: []}
      train_on: {description: "A webcam archive (webcams:, curated first) or a fractal store (fractals:) to train on; null = not trained.", type: [string, "null"], default: null}
      train: {description: "This model's training settings, merged over the shared train: section.", type: object, default: {}}
      mean_file: {description: "A mean image subtracted instead of the network's per-channel mean: a (3, 256, 256) B, G, R .npy (the authors' amosnet_mean.npy for AMOSNet/HybridNet caffemodels) or a .binaryproto; cropped like the image. null = the per-channel mean.", type: [string, "null"], default: null}
      input_norm: {description: "Per-image front end before Caffe's mean subtraction, the same for training, references and queries (vprscale.deep.nets.preprocess.normalise_input): none (Caffe's), standardise, histeq (grey histogram equalisation), clahe (on L*), lcn (local contrast normalisation of the grey image) or lcn_colour (lcn's grey as CIELAB's L*, the image's a*, b* kept).", enum: [none, standardise, histeq, clahe, lcn, lcn_colour], default: none}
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
      curate:
        description: >
          This archive's own curate: keys, merged over curate: (e.g. months: [] for a real
          archive of every month beside the SPED-like synthetic one of February and August).
        type: object
        default: {}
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
      seed: {description: "Random seed (same seed = byte-identical images); below 2**31, apart from the webcam archive's worlds.", type: integer, minimum: 0, maximum: 2147483647, default: 0}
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
      holdout_cameras: {description: "Held-out places: cameras that are no class of training, each captured once in day (the reference), dusk, night, winter and fog, for the place validation of training (vprscale.deep.train.places); 0 = none.", type: integer, minimum: 0, maximum: 40000, default: 0}
      cameras_per_world: {description: "Cameras on one street (1 = every camera its own world): k > 1 puts k consecutive cameras, training or held-out, in slots along one street, so that a place must be told from the other places of its world, as on a route; no default here so that configs without it keep their parameters (the generator's default is 1).", type: integer, minimum: 1, maximum: 8}
      holdout_route_frames: {description: "0 = none; N >= 10: a held-out route (one more street, never a route benchmark's world) driven as the route benchmark drives, N frames 3 m apart in day, dusk, night, winter and fog; the place validation scores it as route_<condition>, frame-aligned, +-2 frames. No default here, so that configs without it keep their parameters.", type: integer, minimum: 0, maximum: 1000}
      holdout_routes: {description: "How many held-out routes (each its own street of holdout_route_frames frames), matched as one database of their day frames; the generator's default is 1. No default here, so that configs without it keep their parameters.", type: integer, minimum: 1, maximum: 32}
      camera_pose: {description: "mounted (an AMOS webcam: 1.8-7 m up, up to 5 m aside, focal 0.7-1.3, horizon 30-50%, aimed up to 20% aside) or street (a vehicle's camera as on the routes: 1.6 m up, within 1 m of the centre line, focal 1.0, horizon 46%, aimed within 2% aside); the same draws either way, so worlds, times and conditions are the same. The generator's default is mounted; no default here.", enum: [mounted, street]}
      snowy_cameras: {description: "Share of cameras in a snowy climate, whose daytime captures in Dec-Mar are winter (snow) with probability snow_probability. The generator's default is 0.5; no default here, so that configs without it keep their parameters.", type: number, minimum: 0, maximum: 1}
      snow_probability: {description: "At a snowy camera, the probability that a daytime capture in the snow months is winter; the generator's default is 0.75 (no default here).", type: number, minimum: 0, maximum: 1}
      fog_probability: {description: "Probability that any other daytime capture is fog; the generator's default is 0.08 (no default here). fog_probability + rain_probability must not exceed 1.", type: number, minimum: 0, maximum: 1}
      rain_probability: {description: "Probability that any other daytime capture is rain; the generator's default is 0.1 (no default here).", type: number, minimum: 0, maximum: 1}
