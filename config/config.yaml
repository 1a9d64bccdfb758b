# The embedded demo: raw captures of the five Vero materials (resources/demo/, made from the virtual
# setup at the paper's Table 1 by scripts/make_demo_data.py), calibrated, extracted and fitted against
# a dictionary of the paper's mu and alpha axes at three g (Elek et al. 2021, Sect. 4-6). Every key, its default and its meaning:
# workflow/schemas/config.schema.yaml.
setup:
  glass_slip: {thickness_mm: 0.17, ior: 1.52}
  gel: {thickness_mm: 0.02, ior: 1.33}
  sample: {ior: 1.5, roughness: 0.0}
  reflector:
    albedo_source: calibration   # the dictionary uses the albedos the calibration measures on the bare reflector
    white_albedo: [0.985, 0.972, 0.971]   # used when albedo_source is config
    black_albedo: [0.024, 0.023, 0.026]
    roughness: 0.0
  illumination: {kind: ring, theta_min_deg: 30.0, theta_max_deg: 60.0}
  record: {pixels: 200, width_mm: 10.0, height_mm: 10.0}
grid:   # the paper's full mu and alpha axes (Sect. 5.3), three anisotropies: 14,022 records. The samples
        # are 0.5 and 1 mm; the 0.2 mm records tell which thickness would make a flat channel
        # discriminable (Sect. 6)
  mu_per_mm: [1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0, 7.5, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0, 20.0, 22.0, 24.0, 26.0, 28.0, 30.0]
  alpha: [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.875, 0.9, 0.915, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99, 0.993, 0.995, 0.996, 0.997, 0.998, 0.999, 0.9991, 0.9993, 0.9995, 0.9997, 0.9999, 0.99993, 0.99999]
  g: [0.2, 0.4, 0.6]
  t_mm: [0.2, 0.5, 1.0]
render:
  variant: llvm_ad_rgb
  integrator: fast         # stepedge.render.fastpath: one path set per (t, g, mu) -> whole alpha axis, all channels
  paths_per_set: 49152     # ~1/5 of the paper's 250k-spp noise level in variance (see stepedge.render.fastpath)
  passes: 16
  spp: 1024                # volpath only
  spp_per_pass: 512
  max_depth: 1024
  seed: 1
  shard_size: 12           # path sets per job (29 jobs)
  threads: 1
robustness:   # the setup-sensitivity study (Fig. 11) at demo size; every key: the schema
  reflector_roughness_base: 0.15   # the reflector-roughness row perturbs a coated print of the paper's roughness
fit:
  # the demo's captures are made at gamma = 1 exactly; the paper's range [0.8, 1] (Sect. 4.2) would put
  # it on the range's end, and every channel's status would say gamma_at_bound
  gamma: {max: 1.05}
  # the line spread the calibration measures on the bare reflector (the default): the demo's captures
  # photograph the continuous profiles their records average
  blur: {mode: measured}
