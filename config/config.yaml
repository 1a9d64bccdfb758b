# The embedded demo: a small dictionary in the paper's virtual setup (Elek et al. 2021, Sect. 4.1,
# 5.1-5.3) that renders in a few minutes on two cores. Every key, its default and its meaning:
# workflow/schemas/config.schema.yaml.
setup:
  glass_slip: {thickness_mm: 0.17, ior: 1.52}
  gel: {thickness_mm: 0.02, ior: 1.33}
  sample: {ior: 1.5, roughness: 0.0}
  reflector:
    white_rgb: [0.985, 0.972, 0.971]
    black_rgb: [0.024, 0.023, 0.026]
    roughness: 0.0
  illumination: {kind: ring, theta_min_deg: 30.0, theta_max_deg: 60.0}
  record: {pixels: 200, width_mm: 10.0, height_mm: 10.0}
grid:
  mu_per_mm: [2.0, 5.0, 10.0]
  alpha: [0.5, 0.9, 0.99]
  g: [0.0, 0.4, 0.8]
  t_mm: [0.5, 1.0]
render:
  variant: llvm_ad_rgb
  integrator: volpath
  spp: 1024
  spp_per_pass: 512
  max_depth: 1024
  seed: 1
  shard_size: 6
  threads: 1
