# The paper's full setup and dictionary (Elek et al. 2021): Sect. 5.1-5.3, 38 mu x 41 alpha x 11 g x 2 t
# = 34,276 records of 200 pixels at the noise of 250k samples per pixel. Use with: snakemake --configfile config/paper.yaml
# (Snakemake merges it over config/config.yaml). A dictionary-only run: point samples and
# calibration_sheet at your own sheets to measure with it.
samples: null
calibration_sheet: null
setup:
  glass_slip: {thickness_mm: 0.17, ior: 1.52}
  gel: {thickness_mm: 0.02, ior: 1.33}   # gel thickness not reported: thin, pressed out
  sample: {ior: 1.5, roughness: 0.05}
  reflector:
    albedo_source: config   # the paper's calibrated albedos (Sect. 5.2)
    # measured: the bare print's reflectance factor in air, as calibrated; the base albedo under the
    # coating is solved from it (about 0.996 for 0.985 at roughness 0.15; docs/inputs.md)
    albedo_meaning: measured
    white_albedo: [0.985, 0.972, 0.971]
    black_albedo: [0.024, 0.023, 0.026]
    roughness: 0.15
  illumination: {kind: ring, theta_min_deg: 30.0, theta_max_deg: 60.0}   # toroidal emitter at ~45 deg
  record: {pixels: 200, width_mm: 10.0, height_mm: 10.0}
grid:
  mu_per_mm: [1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0, 7.5, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0, 20.0, 22.0, 24.0, 26.0, 28.0, 30.0]
  alpha: [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.875, 0.9, 0.915, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99, 0.993, 0.995, 0.996, 0.997, 0.998, 0.999, 0.9991, 0.9993, 0.9995, 0.9997, 0.9999, 0.99993, 0.99999]
  g: [0.0, 0.1, 0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.8]
  t_mm: [0.5, 1.0]
render:
  variant: llvm_ad_rgb
  integrator: fast         # the glossy reflector is geometry (a coating over the Lambertian print): the fast renderer takes it
  paths_per_set: 360448    # the paper's noise (volpath's per-pixel stderr at 250k spp) at its worst record, benchmarks/bench_fastpath.py
  passes: 16
  spp: 250000              # volpath only (render.integrator: volpath, the paper's own estimator)
  spp_per_pass: 1000
  max_depth: 4096
  seed: 1
  shard_size: 8            # path sets per job: 105 jobs
  threads: 1
fit:
  blur: {mode: none}   # the paper's estimator: Eq. 1-4 on the records as rendered, a blur-free step (Sect. 3)
