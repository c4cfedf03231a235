# The stage graph. Each stage: its module under stages/, the stages it reads, what it writes,
# and parameter defaults (the module's Params dataclass holds the full list with types).
# Override with profiles (`hoi run --profile small`) or `--set stage.param=value`.
cache_root: cache

stages:
  dataset:
    module: stages.dataset
    description: Synthetic HOI frames (Anny bodies + procedural objects, ray-cast) or BEHAVE, per split, and the shapes table.
    outputs: [shapes, train, val, test]
  # More training frames for the detector (the scale it must read from the body improves with
  # data, docs/detection.md) and, optionally, the body regressor: the dataset stage with another
  # seed, so other shapes and people. Read only when train_detector, train_category or
  # train_human has extra_frames on; no other stage sees these frames.
  detector_frames:
    module: stages.dataset
    description: Extra synthetic training frames (another seed), read by train_detector, train_category and train_human with extra_frames only.
    optional: true
    params: {seed: 1, n_val: 0, n_test: 0}
    outputs: [shapes, train, val, test]
  # Frames that neither the detector nor the body regressor trained on (a third seed: other shapes
  # and people), for the learned object placement (train_placement): its inputs must carry the
  # errors that detect and human make on unseen images, as on the test split.
  placement_frames:
    module: stages.dataset
    description: Held-out synthetic frames (another seed), read by placement_detect, placement_human and train_placement only.
    optional: true
    params: {seed: 2, n_val: 0, n_test: 0}
    outputs: [shapes, train, val, test]
  sdf:
    module: stages.sdf
    description: Truncated signed distance grids of every shape (libigl, winding-number signs).
    inputs: [dataset]
    outputs: [sdf, centre, scale, ok, error, mesh]
  train_pvqvae:
    module: stages.train_pvqvae
    description: Train the patch-wise VQ-VAE shape prior on the SDF grids.
    inputs: [sdf]
    outputs: [pvqvae.pt, history]
  encode:
    module: stages.encode
    description: Encode every shape to its k^3 codebook indices; reconstruction IoU and Chamfer.
    inputs: [sdf, train_pvqvae]
    outputs: [codes, iou, chamfer_cm]
  train_detector:
    module: stages.train_detector
    description: Train the single-stage 3D box detector (human and object boxes, category).
    inputs: [dataset, detector_frames]  # detector_frames: read for extra_frames only (inputs_used)
    outputs: [model.pt]
  # The category read again from a full-resolution crop of the detected object box (optional: it
  # runs when detect fuses it in, detect.category_fusion > 0).
  train_category:
    module: stages.train_category
    description: Train the category head on full-resolution crops of the object boxes.
    optional: true
    inputs: [dataset, detector_frames]  # detector_frames: read for extra_frames only (inputs_used)
    outputs: [model.pt]
  detect:
    module: stages.detect
    description: Predict the human's and the object's 3D boxes per image.
    inputs: [dataset, train_detector, train_category]  # train_category: read for category_fusion > 0 only (inputs_used)
    outputs: [object, human, category]
  train_human:
    module: stages.train_human
    description: Train the body regressor (Anny pose, phenotypes, weak-perspective camera).
    inputs: [dataset, detector_frames]  # detector_frames: read for extra_frames only (inputs_used)
    outputs: [model.pt]
  human:
    module: stages.human
    description: Regress the body and align it into the real camera.
    inputs: [dataset, train_human, detect]  # detect: read for crop_source=detect or heading_fusion=spread only (stages/human.py inputs_used)
    outputs: [vertices, joints, keypoints2d, residual_px]
  # detect and human with the profile's params (params_from) on placement_frames' train split,
  # what train_placement learns from; nothing else reads them.
  placement_detect:
    module: stages.detect
    description: detect on placement_frames (the profile's detect params, their train split).
    optional: true
    params_from: detect
    params: {split: train}
    inputs: {dataset: placement_frames, train_detector: train_detector, train_category: train_category}
    outputs: [object, human, category]
  placement_human:
    module: stages.human
    description: human on placement_frames (the profile's human params, their train split).
    optional: true
    params_from: human
    params: {split: train}
    inputs: {dataset: placement_frames, train_human: train_human, detect: placement_detect}
    outputs: [vertices, joints, keypoints2d, residual_px]
  train_placement:
    module: stages.train_placement
    description: Learn the object box's offset, dims factors and turn from detect's box in the reconstructed body's frame (read by decode.placement=learned).
    optional: true
    inputs: {dataset: placement_frames, detect: placement_detect, human: placement_human}
    outputs: [model.pt]
  train_decoder:
    module: stages.train_decoder
    description: Train the autoregressive transformer over shape codes, conditioned on image and body.
    inputs: [dataset, encode, train_pvqvae]
    outputs: [model.pt]
  decode:
    module: stages.decode
    description: Decode each object's codes (KV-cache sampling) and its SDF through the PVQ-VAE decoder.
    inputs: [dataset, train_pvqvae, train_decoder, detect, human, train_placement]  # detect, human: predicted boxes only; train_placement: placement=learned only
    outputs: [codes, log_prob, sdf, box]
  mesh:
    module: stages.mesh
    description: Marching cubes of each decoded SDF, placed in the camera frame through its box.
    inputs: [dataset, sdf, decode]
    outputs: [object, selected, category_mean]
  score:
    module: stages.score
    description: BEHAVE protocol - Procrustes on the body, Chamfer (cm) and F-score, tables and figures.
    inputs: [dataset, mesh, human]
    outputs: [report.md, results.json, object]

profiles:
  # For tests: seconds per stage.
  tiny:
    dataset: {n_train: 20, n_val: 4, n_test: 6, shapes_per_category: 1, image_width: 128, image_height: 96}
    sdf: {resolution: 16}
    train_pvqvae: {n_codes: 32, code_dim: 16, enc_width: 64, dec_channels: 16, dec_blocks: 1, mlp_hidden: 32, steps: 40, batch_size: 8, points_per_shape: 512, warmup: 5, restart_every: 10, eval_every: 20, val_max: 8}
    encode: {chamfer_samples: 2000}
    train_decoder: {d_model: 32, n_heads: 2, n_layers: 1, d_ff: 64, token_dim: 16, pe_freqs: 2, image_channels: 8, pose_freqs: 2, pose_dim: 8, cnn_widths: [8, 16], input_width: 64, input_height: 48, steps: 30, batch_size: 4, warmup: 5, eval_every: 15, log_every: 10}
    score: {samples: 2000, figures: 2, figure_size: 96}
    train_detector: {input_width: 64, input_height: 48, stem: 8, widths: [8, 16, 16, 32], head_width: 16, epochs: 2, batch_size: 8}
    train_category: {width: 8, crop_size: 24, epochs: 2, batch_size: 8}
    detect: {category_fusion: 0.5}
    train_human: {input_size: 32, width: 8, hidden: 64, steps: 20, batch_size: 8, body_batch: 2, eval_every: 10}
    human: {align_steps: 30, chamfer_samples: 1000}
    placement_frames: {n_train: 8, shapes_per_category: 1, image_width: 128, image_height: 96}
    train_placement: {epochs: 20, eval_every: 10, members: 2, dims_members: 1, rotation_members: 1}
  # The method as shipped: how detect, human, decode and mesh use the trained models. small, demo
  # and paper extend it, so the profile that trains the shipped weights and the one that runs them
  # reconstruct alike.
  method:
    # the category read again from a full-resolution crop of detect's object box (train_category)
    # and fused with the detector's; the weight 0.7 chosen on the val split of the orbit cameras
    # (category accuracy 0.682 -> 0.860; bench/category.py, docs/detection.md)
    detect: {category_fusion: 0.7}
    # the body's heading fused with detect's human box (val: median error 5.2 against 8.5 degrees,
    # weakly correlated), each weighted by how far its flip test's two headings disagree; the
    # sigmas chosen on the val split (docs/human.md)
    human: {heading_fusion: spread}
    # top-k sampling, 8 shapes per object; empty_bias and fill_weight chosen on the val split for
    # the small profile's CPU transformer, which leaves too many cells empty; mesh keeps the
    # consensus sample, leaning to the fuller; anchor_shift (predicted boxes: the object follows
    # half the gap between the body and detect's human box) chosen on the val split too
    # (docs/reconstruction.md); with predicted boxes the learned placement then moves the anchored
    # centre to where the object sits relative to the body (train_placement, trained on the
    # held-out placement_frames: val centre error after the body's alignment 13.5 -> 8.5 cm on the
    # orbit cameras, 9.87 -> 6.10 cm on the rig)
    decode: {strategy: topk, top_k: 30, samples: 8, empty_bias: 2.0, anchor_shift: 0.5, placement: learned}
    mesh: {fill_weight: 0.5}
  # The method with the weights that `hoi run --profile small` trained, shipped under models/ by
  # `make weights`, reading nothing but the image and K: predicted boxes, and the body cropped
  # around detect's human box. demo and photos extend it.
  shipped:
    extends: method
    train_pvqvae: {weights: models/train_pvqvae.pt}
    train_detector: {weights: models/train_detector.pt}
    train_category: {weights: models/train_category.pt}
    train_human: {weights: models/train_human.pt}
    human: {crop_source: detect}
    train_decoder: {weights: models/train_decoder.pt}
    train_placement: {weights: models/train_placement.pt}
    decode: {box_mode: predicted}
  # What `make demo` runs: the shipped method on the synthetic test split (shapes never trained on).
  demo:
    extends: shipped
    dataset: {n_train: 0, n_val: 0, n_test: 100, shapes_per_category: 3, cameras: rig}  # the small profile's cameras
  # The shipped method on a test split that no training frame resembles: `hoi run score --profile
  # shift` (`--set decode.box_mode=gt` for GT boxes; bench/generalisation.py sets it beside demo).
  # Seed 7: shapes and people of no training seed (dataset 0, detector_frames 1, placement_frames
  # 2). World cameras past the training ones by a margin: the rig's 92.5 degree field of view, 1.5 m
  # height and 2.4-3.6 m distance against 30-85 degrees (the world default 40-90 and a 10 degree
  # margin below it), heights 0.2-2.8 m and distances 1.2-7 m (the world defaults' 0.3-2.5 and
  # 1.5-6 widened), pitch up to 70 degrees down, roll up to 8; lights 8-30 degrees high (training:
  # 25-75), so long shadows and dark, back-lit bodies; busier backdrops (a 16-row grid of tonal
  # blobs against 5).
  shift:
    extends: shipped
    dataset: {n_train: 0, n_val: 0, n_test: 100, shapes_per_category: 3, seed: 7, cameras: world,
              world_hfov: [30, 85], world_distance: [1.2, 7.0], world_height: [0.2, 2.8], world_pitch: [-30, 70],
              world_roll: 8, light_elevation: [8, 30], background_cells: 16}
  # The shipped method on a folder of your own photos: `hoi run mesh --profile photos --set
  # dataset.root=DIR`, then `hoi export mesh OUT --format glb` (no ground truth, so no score).
  photos:
    extends: shipped
    dataset: {source: images, n_test: -1}
  # The shipped method on a BEHAVE root: `hoi run score --profile behave --set dataset.root=ROOT`
  # scores every frame of its test split (camera k1) with predicted boxes (docs/behave.md). BEHAVE has
  # one template per object, so the category-mean baseline is there the GT template: an oracle.
  behave:
    extends: shipped
    dataset: {source: behave, n_train: 0, n_val: 0, n_test: -1}
  # CHORE's protocol on a BEHAVE root: `--set dataset.root=ROOT --set dataset.test_sequences=SPLIT`
  # (CHORE's split file, key `seqs`); frames without CHORE's full object mask are skipped and
  # counted, visibility is taken at the masks' native size, and the main number is over the frames
  # >= 30 % visible (docs/behave.md).
  chore:
    extends: behave
    dataset: {full_masks: required}
    score: {protocol: chore}
  # The method trained from scratch on a 2-core CPU. The frames are seen from a fixed camera rig,
  # as BEHAVE's Kinects stand (each camera 1.5 m high, 3.0 m from the capture centre, looking at
  # 0.8 m, full azimuth: the dataset stage's cameras=rig): one point of the orbit's viewpoints
  # (elevation 0-35 degrees, 2-4.5 m), whose fixed height and pitch let the detector read the scale
  # from the floor (object box IoU 0.533 against 0.350 with the orbit cameras; docs/detection.md).
  # The `orbit` profile below is this one seen from the orbit cameras.
  small:
    extends: method
    dataset: {n_train: 5000, n_val: 500, n_test: 1000, shapes_per_category: 34, cameras: rig}  # 34 + 8 + 8 per category: 1,000 shapes
    sdf: {resolution: 32}
    train_pvqvae: {steps: 3000}
    train_decoder: {steps: 3000, batch_size: 16}
    # 20,000 more frames of other shapes and people, for the detector, the category head and the
    # body regressor: more data, not more steps (docs/detection.md, docs/human.md)
    detector_frames: {n_train: 20000, shapes_per_category: 136, cameras: rig}
    # 5,000 frames of 680 other shapes for the learned placement
    placement_frames: {n_train: 5000, shapes_per_category: 34, cameras: rig}
    # 44 epochs of 782 steps: 34,408 steps, under bf16 autocast (amp) on a CPU with AVX-512 BF16
    # or AMX (float32, channels-last, without them). No zoom augmentation: with one camera in
    # every frame random focal lengths only hide the scale the fixed camera gives (the orbit
    # profile keeps it; docs/detection.md)
    train_detector: {epochs: 44, extra_frames: true, eval_every: 1, zoom: 0.0, amp: true, threads: 2}
    # the category head that detect fuses in, trained on the 25,000 frames of dataset +
    # detector_frames for 24 epochs (docs/detection.md)
    train_category: {extra_frames: true, epochs: 24, threads: 2}
    # 20,000 steps on the 25,000 frames of dataset + detector_frames (docs/human.md)
    train_human: {steps: 20000, eval_every: 500, extra_frames: true, threads: 2}
  # The small profile seen from the orbit cameras (the dataset stage's default: full azimuth,
  # elevation 0-35 degrees, 2-4.5 m), the detector trained 33 epochs with the zoom augmentation
  # against over-fitting. Varied viewpoints hide the scale: object box IoU 0.350, human 0.612,
  # object centre 12.4 cm (docs/detection.md). Its trained weights are not shipped.
  orbit:
    extends: small
    dataset: {cameras: orbit}
    detector_frames: {cameras: orbit}
    placement_frames: {cameras: orbit}
    train_detector: {epochs: 33, zoom: 0.2}
  # The small profile with the detector's extra frames seen from world cameras (any field of view
  # 40-90 degrees, 0.3-2.5 m high, 1.5-6 m away, pitched and rolled, the person anywhere and
  # sometimes cut) in the varied appearance (several tinted lights, patterned floors and backdrops,
  # skin tones and clothes, blur, noise, JPEG), beside the rig frames of `dataset` (issue 41): the
  # detector trained 36 epochs on the 15,000 frames. Scored on both splits with
  # `python bench/generalisation.py --set train_detector.weights=MODEL`: shift 53.7 -> 26.7 cm,
  # demo 7.1 -> 16.8 cm with predicted boxes (docs/results.md), so not shipped.
  world:
    extends: small
    detector_frames: {n_train: 10000, cameras: world, appearance: varied}
    train_detector: {epochs: 36}
  # The small profile's transformer reading a 64 px crop around the object's code cube (a stride-4
  # CNN of 64 channels) instead of the whole frame at 160 x 120, trained with the category and the
  # joint distances dropped for 30 % of the objects each, so that the image must carry the shape
  # (issue 47). On the shipped prior: `hoi run train_decoder --profile crops`; scored on the demo
  # split with `python bench/conditioning.py --set train_decoder.weights=MODEL`. At 3,000 steps it
  # reads the image more but decodes worse than the shipped model (docs/results.md): not shipped.
  crops:
    extends: small
    train_pvqvae: {weights: models/train_pvqvae.pt}
    train_decoder: {crop_size: 64, cnn_widths: [32, 64], cnn_blocks: 2, image_channels: 64, category_dropout: 0.3,
                    pose_dropout: 0.3}
  # Paper-sized settings, for a GPU machine: AutoSDF's transformer and grid sizes, and the method's
  # choices (its empty_bias, fill_weight and anchor_shift were chosen on the small profile's val
  # split, not for this transformer). The project's additions to the method (the decoder's
  # category embedding, cell head, token noise and box corners; the PVQ-VAE's loss and optimiser)
  # stay as in the small profile (docs/method.md).
  paper:
    extends: method
    dataset: {n_train: 20000, n_val: 1000, n_test: 2000, shapes_per_category: 200}
    train_detector: {input_width: 320, input_height: 240, stem_stride: 4, widths: [32, 64, 128, 256], head_width: 96, epochs: 80}
    sdf: {resolution: 64}
    train_pvqvae: {n_codes: 512, code_dim: 256, encoder: conv, enc_width: 64, dec_channels: 128, dec_upsample: 2, mlp_hidden: 128, steps: 40000, batch_size: 32, points_per_shape: 16384, eval_every: 2000, val_max: 256, save_every: 1000}
    train_decoder: {order: random, d_model: 768, n_heads: 12, n_layers: 12, d_ff: 256, dropout: 0.1, token_dim: 256, image_channels: 256, pose_dim: 128, cnn_widths: [64, 128, 256, 512], cnn_blocks: 2, input_width: 320, input_height: 240, steps: 100000, batch_size: 32, lr: 1.0e-4, warmup: 2000, eval_every: 5000, val_max: 1000}
    decode: {batch: 32}
    score: {figures: 12}
