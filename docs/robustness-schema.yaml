# To merge into src/stepedge/config.schema.yaml under `properties:` (top level). The defaults are those
# of stepedge.robustness.DEFAULTS (tests/test_robustness.py checks that they agree).
robustness:
  description: "Setup sensitivity study (Sect. 6.1, Fig. 11): a second dictionary at one g over a (mu, alpha) grid shown over (mu_a, mu_s), with +/- differential profiles along setup parameters; rules robustness_render and robustness_analyse."
  type: object
  default: {}
  additionalProperties: false
  properties:
    size: {description: "Layout: 'demo' (4 t x 5 mu x 5 alpha, 16384 paths per set, a few minutes on 2 cores) or 'paper' (4 t x 25 mu x 20 alpha = 2000 records, 30k profiles, 262144 paths per set). Explicit keys below override it.", type: string, enum: [demo, paper], default: demo}
    g: {description: Henyey-Greenstein anisotropy of the study's dictionary., type: number, exclusiveMinimum: -1, exclusiveMaximum: 1, default: 0.4}
    t_mm: {description: Sample thicknesses in mm (columns of Fig. 11)., type: array, minItems: 1, items: {type: number, exclusiveMinimum: 0}, default: [0.1, 0.2, 0.5, 1.0]}
    mu_per_mm: {description: "Extinction axis (1/mm, increasing); null: the layout's (geometric, 1-30 /mm). One path set per (t, mu) serves the whole alpha axis.", type: ["array", "null"], items: {type: number, exclusiveMinimum: 0}, minItems: 1, default: null}
    alpha: {description: "Albedo axis (increasing, in (0, 1]); null: the layout's (even in logit alpha, 0.5-0.999 demo, 0.5-0.9995 paper).", type: ["array", "null"], items: {type: number, exclusiveMinimum: 0, maximum: 1}, minItems: 1, default: null}
    paths_per_set: {description: "Fast renderer paths per path set; null: the layout's (demo 16384, paper 262144). A multiple of passes.", type: ["integer", "null"], minimum: 2, default: null}
    passes: {description: "Independent passes per path set (batch-means stderr, and the half-sample Monte Carlo floor); null: the layout's (demo 4, paper 16).", type: ["integer", "null"], minimum: 2, default: null}
    volpath_spp: {description: "Samples per pixel of the records rendered with stock volpath (every profile with a reflector roughness > 0, which the fast renderer refuses); null: the layout's (demo 32, paper 1024).", type: ["integer", "null"], minimum: 2, default: null}
    seed: {description: "Base seed of the study; null: render.seed. Every profile of a (t, mu) uses the base's seed (common random numbers).", type: ["integer", "null"], minimum: 0, maximum: 4294967295, default: null}
    perturbed: {description: Setup parameters perturbed (rows of Fig. 11)., type: array, minItems: 1, uniqueItems: true, items: {type: string, enum: [gel_thickness, gel_ior, reflector_white, reflector_black, reflector_roughness, sample_roughness, sample_thickness]}, default: [gel_thickness, gel_ior, reflector_white, reflector_black, reflector_roughness, sample_roughness, sample_thickness]}
    deltas:
      description: "Perturbation (+ and -) of each parameter, from its base value, clamped to its bounds (roughness and albedo in [0, 1], IOR > 1, lengths > 0); albedo deltas apply to every channel."
      type: object
      default: {}
      additionalProperties: false
      properties:
        gel_thickness: {description: Gel layer thickness delta in mm., type: number, minimum: 0, default: 0.01}
        gel_ior: {description: Gel refractive index delta., type: number, minimum: 0, default: 0.02}
        reflector_white: {description: White reflector albedo delta., type: number, minimum: 0, default: 0.01}
        reflector_black: {description: Black reflector albedo delta., type: number, minimum: 0, default: 0.01}
        reflector_roughness: {description: Reflector GGX roughness delta., type: number, minimum: 0, default: 0.05}
        sample_roughness: {description: Sample surface GGX roughness delta., type: number, minimum: 0, default: 0.02}
        sample_thickness: {description: Sample thickness delta in mm., type: number, minimum: 0, default: 0.02}
    reflector_roughness_base: {description: "Base reflector roughness of the reflector-roughness row only; null: setup.reflector.roughness. With a Lambertian base (0) the + side compares it with a coated (roughplastic) reflector; e.g. 0.15 (the paper's estimate) studies the roughness of a coated reflector.", type: ["number", "null"], minimum: 0, maximum: 1, default: null}
    noise_correction: {description: "Remove each differential's Monte Carlo floor (Eq. 2 of a signal-free null difference from the two half-samples) in quadrature from both norms of Eq. 2 before normalising.", type: boolean, default: true}
    target:
      description: The profile distance to stay below, for the required accuracies (target / sensitivity, first order).
      type: object
      default: {}
      additionalProperties: false
      properties:
        mode: {description: "'noise': per record, the Eq. 2 distance white noise of noise_sigma per pixel produces on the base profile; 'fixed': distance.", type: string, enum: [noise, fixed], default: noise}
        distance: {description: Target distance when mode is 'fixed'., type: number, exclusiveMinimum: 0, default: 0.05}
        noise_sigma: {description: Per-pixel noise (reflectance factor) of a measured profile when mode is 'noise'., type: number, exclusiveMinimum: 0, default: 0.002}
