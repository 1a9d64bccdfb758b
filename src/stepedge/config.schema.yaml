$schema: "https://json-schema.org/draft/2020-12/schema"
title: stepedge configuration
description: >
  Everything that determines a stepedge run: the virtual measurement setup (Sect. 4.1, 5.1, 5.2 of
  Elek et al. 2021), the dictionary grid (Sect. 5.3) and how it is rendered. Lengths in millimetres.
type: object
additionalProperties: false
properties:
  materials:
    description: Names of the materials measured; the sample sheet may name no others.
    type: array
    minItems: 1
    uniqueItems: true
    items: {type: string, pattern: "^[A-Za-z0-9_-]+$"}
    default: [Cyan, Magenta, Yellow, BlackPlus, PureWhite]
  material_codes:
    description: Short codes of the materials for the Table 1 layout (a material without one is shown by its name).
    type: object
    additionalProperties: {type: string}
    default: {Cyan: C, Magenta: M, Yellow: Y, BlackPlus: K, PureWhite: W}
  samples:
    description: "Sample sheet (TSV: material, thickness_mm, capture, path to the raw file or to a profile CSV); null for a dictionary-only run."
    type: ["string", "null"]
    default: config/samples.tsv
  bands:
    description: "The spectral bands (channels) measured, in the dictionary's channel order: each a name, or {name, wavelength_nm, fwhm_nm} with the band's centre wavelength and width in nm (wavelength null: none; with every band's wavelength the Mitsuba export also writes spectra). Colour raw photographs give the camera's R, G, B (the default); a monochrome raw gives one band (several bands: one monochrome raw per band, the sample sheet's band column); other bands come in as profile CSVs (sample_input: profiles) with one column per band. setup.reflector.white_albedo and black_albedo hold one albedo per band."
    type: array
    minItems: 1
    items:
      oneOf:
        - {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
        - type: object
          additionalProperties: false
          required: [name]
          properties:
            name: {description: "The band's name (a column of the profile CSVs, a channel of the tables).", type: string, pattern: "^[A-Za-z0-9_.-]+$"}
            wavelength_nm: {description: "The band's centre wavelength in nm; null: not given. The colour-checker calibration of a band other than the camera's R, G, B needs it.", type: ["number", "null"], exclusiveMinimum: 0, default: null}
            fwhm_nm: {description: "Full width at half maximum in nm of the band's spectral response, taken as a Gaussian about wavelength_nm: the calibration weights the colour checker's reference spectra by it times calibration.illuminant (10 nm: a typical interference filter).", type: number, exclusiveMinimum: 0, default: 10.0}
    default: [R, G, B]
  sample_input:
    description: "What the sample sheet's paths point at: 'raw' photographs (colour raws give the camera's R, G, B, bands the default [R, G, B]; monochrome raws one band each: one band, or a band column in the sheet; each band with its wavelength_nm) or 'profiles' extracted elsewhere (CSV: x_mm and one column per band, e.g. R, G, B, with optional <band>_sd)."
    type: string
    enum: [raw, profiles]
    default: raw
  calibration_sheet:
    description: "Calibration sheet (YAML: colour_checker, flat_field, reflector raw files, each a file or, with several bands other than R, G, B, a mapping band -> file; square_mm, checker_corners_px); null when no photographs are calibrated."
    type: ["string", "null"]
    default: config/calibration.yaml
  chart_sheet:
    description: "Colour-chart sheet (TSV: patch, recipe as volume fractions of the materials, capture, patch location) for the channels the step edge cannot resolve (status flat_mu; paper Sect. 6); null (the default): no chart. A chart renders the semi-infinite patch table results/dictionary/chart_table.json (rule chart_table) over grid.g."
    type: ["string", "null"]
    default: null
  calibration:
    description: Settings of the calibration stage (Sect. 5.2).
    type: object
    default: {}
    additionalProperties: false
    properties:
      grid_rows: {description: Rows of colour-checker patches., type: integer, minimum: 1, default: 4}
      grid_cols: {description: Columns of colour-checker patches., type: integer, minimum: 1, default: 6}
      patch_window_fraction: {description: Side of the averaging window as a fraction of the patch spacing., type: number, exclusiveMinimum: 0, maximum: 1, default: 0.5}
      camera_sensitivities: {description: "Camera spectral sensitivities (a key of colour.MSDS_CAMERA_SENSITIVITIES) used to turn the checker's reference spectra into camera-RGB reflectances.", type: string, default: "Nikon 5100 (NPL)"}
      illuminant: {description: Illuminant (a key of colour.SDS_ILLUMINANTS) of the reference reflectances., type: string, default: D55}
      linearity_warn_deviation: {description: Worst deviation of a neutral patch from the linear fit above which a warning is given., type: number, exclusiveMinimum: 0, default: 0.01}
      linearity_max_deviation: {description: Worst deviation above which the camera response is refused as non-linear (e.g. a gamma-encoded image)., type: number, exclusiveMinimum: 0, default: 0.03}
      linearity_min_r_squared: {description: Smallest R-squared of the neutral-patch linear fit accepted., type: number, minimum: 0, maximum: 1, default: 0.999}
      linearity_offset: {description: "Offset of the neutral-patch line: 'zero' (through the origin: the raw black level read from the file is the zero) or 'fit' (the intercept is fitted and subtracted, e.g. for veiling glare). The free intercept is reported either way.", type: string, enum: [zero, fit], default: zero}
      flat_sigma_px: {description: Gaussian smoothing of the flat-field map in pixels., type: number, exclusiveMinimum: 0, default: 8.0}
      flat_region_mm: {description: Side of the central measurement region in mm., type: number, exclusiveMinimum: 0, default: 10.0}
      flat_region_centre_px: {description: "Centre [x, y] of the measurement region in pixels; null for the image centre.", type: ["array", "null"], items: {type: number}, minItems: 2, maxItems: 2, default: null}
      flat_max_deviation: {description: Largest mean absolute relative deviation of the flat field allowed in the measurement region (the paper's 1 %)., type: number, exclusiveMinimum: 0, default: 0.01}
      reflector_margin_fraction: {description: Margin kept from checkerboard square borders when averaging albedos (fraction of a square)., type: number, minimum: 0, exclusiveMaximum: 0.5, default: 0.15}
      reflector_trim: {description: Fraction trimmed at each end for the robust albedo mean., type: number, minimum: 0, exclusiveMaximum: 0.5, default: 0.1}
  profile:
    description: Settings of profile extraction (Sect. 4, 5.5); the crop and pixel grid are those of setup.record.
    type: object
    default: {}
    additionalProperties: false
    properties:
      average: {description: "Robust average along the edge: 'clipped' mean (rows beyond clip_sigmas robust sd of the median dropped; unbiased for skewed photon counts), 'trimmed' mean (biased low for dark, low-count channels) or 'median'.", type: string, enum: [clipped, trimmed, median], default: clipped}
      trim_fraction: {description: Fraction of rows trimmed at each end for the trimmed mean., type: number, minimum: 0, exclusiveMaximum: 0.5, default: 0.2}
      clip_sigmas: {description: "Clipping distance of the clipped mean, in robust sd (1.4826 MAD).", type: number, exclusiveMinimum: 0, default: 4.0}
      crop_centre_y_px: {description: "Row on which the crop is centred; null for the image centre.", type: ["number", "null"], default: null}
      max_angle_deg: {description: Largest edge tilt searched in degrees., type: number, exclusiveMinimum: 0, maximum: 45, default: 10.0}
      edge_window_px: {description: Half-width in pixels of the per-row window used to refine the edge., type: integer, minimum: 2, default: 8}
      interpolation_order: {description: Spline order of the rectifying resampling., type: integer, minimum: 0, maximum: 5, default: 1}
      sd: {description: "The per-pixel noise written with the combined profile of several captures: 'sem' (the standard error of their mean from the captures' own standard errors, which is what is fitted; the spread between the captures is checked against it, profile.capture_agreement) or 'std' (the between-capture standard deviation, smoothed along the profile, a conservative choice). Captures without their own noise (profile files without _sd columns) give none, and the fit estimates it from the combined profile.", type: string, enum: [std, sem], default: sem}
      sd_smoothing_px: {description: "Half-width in pixels of the running mean that smooths the between-capture variance along the profile (two captures give one degree of freedom per pixel).", type: integer, minimum: 0, default: 10}
      capture_agreement:
        description: "The captures of one sample must agree within their noise before they are combined: for each capture and channel, the reduced chi-square (mean over pixels) of its difference from the mean of the other captures, in units of the combined noise (the captures' own standard errors, or their pixel-to-pixel roughness where a profile file gives none, and the floors below added in quadrature). Two captures of different samples (another material's file in the row) differ by hundreds."
        type: object
        default: {}
        additionalProperties: false
        properties:
          mode: {description: "'refuse' (stop, naming the material, thickness and captures) or 'warn' (log a warning and combine them anyway).", type: string, enum: [refuse, warn], default: refuse}
          max_chi2: {description: "Largest reduced chi-square accepted (about 1 for captures that differ by their noise only).", type: number, exclusiveMinimum: 0, default: 4.0}
          floor_relative: {description: "Noise floor per capture as a fraction of the level (reflectance factor): exposure or light drift between captures that is accepted.", type: number, minimum: 0, default: 0.01}
          floor_absolute: {description: "Noise floor per capture in reflectance factor.", type: number, minimum: 0, default: 0.0005}
  fit:
    description: The dictionary fit (Sect. 4.2, 5.6, 6).
    type: object
    default: {}
    additionalProperties: false
    properties:
      lambda: {description: "Weight of the gradient term of the profile distance, Eq. 2 (gradients per record pixel, the differences of neighbouring profile values).", type: number, minimum: 0, default: 20.0}
      n_runner_up: {description: Records listed per fit (best first)., type: integer, minimum: 1, default: 5}
      gamma:
        description: The global scale gamma of the measured profiles (Eq. 1, 3).
        type: object
        default: {}
        additionalProperties: false
        properties:
          mode: {description: "'search' (linear search of Eq. 3 over [min, max]) or 'fixed' (use value).", type: string, enum: [search, fixed], default: search}
          min: {description: Smallest gamma searched., type: number, exclusiveMinimum: 0, default: 0.8}
          max: {description: Largest gamma searched., type: number, exclusiveMinimum: 0, default: 1.0}
          step: {description: Step of the gamma search., type: number, exclusiveMinimum: 0, default: 0.001}
          value: {description: Gamma when mode is 'fixed'., type: number, exclusiveMinimum: 0, default: 1.0}
      g:
        description: The anisotropy the reported fits are constrained to (Eq. 4).
        type: object
        default: {}
        additionalProperties: false
        properties:
          mode: {description: "'select' (the dictionary g minimising the global error of all materials, Eq. 4; the paper's choice for one resin family), 'per_material' (Eq. 4 within each material, for materials whose g differ), 'fixed' (value) or 'free' (unconstrained).", type: string, enum: [select, per_material, fixed, free], default: select}
          value: {description: "g when mode is 'fixed' (a g of the dictionary); null otherwise.", type: ["number", "null"], default: null}
      flat:
        description: Detection of channels too flat to discriminate (Sect. 6).
        type: object
        default: {}
        additionalProperties: false
        properties:
          noise_factor: {description: A neighbouring record closer than this many noise distances is indistinguishable., type: number, exclusiveMinimum: 0, default: 1.0}
          mu_factor: {description: The probed neighbours sit at mu times and over this factor., type: number, exclusiveMinimum: 1, default: 1.25}
          coalbedo_factor: {description: The probed neighbours sit at (1 - alpha) times and over this factor., type: number, exclusiveMinimum: 1, default: 2.0}
          axes: {description: "Flat axes that make a channel untrusted (status flat_mu, flat_coalbedo), of 'mu' and 'coalbedo': an axis is flat when the channel's interval reaches the probed neighbours (mu times and over mu_factor, 1 - alpha times and over coalbedo_factor).", type: array, items: {type: string, enum: [mu, coalbedo]}, minItems: 1, uniqueItems: true, default: [mu, coalbedo]}
      interval:
        description: "The intervals of every fitted channel (stepedge.fit.intervals): a chi-square statistic with the measured noise and the dictionary's low-rank Monte Carlo error, profiled over a sub-grid."
        type: object
        default: {}
        additionalProperties: false
        properties:
          confidence: {description: Confidence of every interval (profile likelihood of one quantity)., type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.95}
          poor_fit_p: {description: "A best fit is 'poor_fit' (the noise model does not explain it) when a chi-square as large or larger has a probability below this at the channel's degrees of freedom (the chi-square distribution's upper tail). The intervals widen by the square root of chi-square over degrees of freedom whenever it is above 1, whatever the status.", type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.001}
          min_sigma: {description: "Smallest per-pixel noise (reflectance factor) of a measured profile: keeps the sd a profile carries, or the one estimated from it, from zero.", type: number, exclusiveMinimum: 0, default: 1.0e-5}
      blur:
        description: "The camera's line spread (focus, photosites, the raw's binning), which the virtual setup lacks (the paper's Eq. 1-4 assume a blur-free step): a Gaussian of sd sigma_mm applied to every record before the fit (stepedge.fit.blur). 'measured' (the default) takes the sd the calibration measured on the bare reflector's edges (calibration.json line_spread.mean_sigma_mm) with raw input, and no blur with profile input (no capture to measure it on: give it with 'fixed'); 'fixed' takes sigma_mm; 'none' fits the records as rendered (the paper's estimator); 'search' chooses it, one for all materials like gamma, by the chi-square of each channel's best records."
        type: object
        default: {}
        additionalProperties: false
        properties:
          mode: {description: "'measured', 'fixed', 'none' or 'search'.", type: string, enum: [measured, fixed, none, search], default: measured}
          sigma_mm: {description: "The line spread's sd in mm for mode 'fixed'.", type: number, minimum: 0, default: 0.0}
          max_mm: {description: Largest sd searched in mm., type: number, exclusiveMinimum: 0, default: 0.1}
          step_mm: {description: Step of the search in mm., type: number, exclusiveMinimum: 0, default: 0.005}
          candidates: {description: "Records per channel (the best by Eq. 1 without blur) whose statistic is evaluated at each sd of the search.", type: integer, minimum: 1, default: 256}
      gradient:
        description: Wavelet estimator of the gradient magnitudes in Eq. 2.
        type: object
        default: {}
        additionalProperties: false
        properties:
          wavelet: {description: Wavelet of the stationary wavelet transform (PyWavelets name)., type: string, default: sym4}
          level: {description: Decomposition levels., type: integer, minimum: 1, default: 4}
          threshold_sigmas: {description: Shrinkage threshold in units of the estimated noise sigma., type: number, minimum: 0, default: 3.0}
  export:
    description: Export of the fitted materials as Mitsuba 3 media.
    type: object
    default: {}
    additionalProperties: false
    properties:
      scene_unit_mm: {description: Length of one scene unit in mm (sigma_t = mu_per_mm * scene_unit_mm)., type: number, exclusiveMinimum: 0, default: 1.0}
  robustness:
    description: "Setup sensitivity study (Sect. 6.1, Fig. 11): a second dictionary at one g over a (mu, alpha) grid shown over (mu_a, mu_s), with +/- differential profiles along setup parameters; rules robustness_render and robustness_analyse."
    type: object
    default: {}
    additionalProperties: false
    properties:
      size: {description: "Layout: 'demo' (4 t x 5 mu x 5 alpha, 131072 paths per set, a minute or two on 2 cores) or 'paper' (4 t x 25 mu x 20 alpha = 2000 records, 30k profiles, 262144 paths per set). Explicit keys below override it.", type: string, enum: [demo, paper], default: demo}
      g: {description: Henyey-Greenstein anisotropy of the study's dictionary., type: number, exclusiveMinimum: -1, exclusiveMaximum: 1, default: 0.4}
      t_mm: {description: Sample thicknesses in mm (columns of Fig. 11)., type: array, minItems: 1, items: {type: number, exclusiveMinimum: 0}, default: [0.1, 0.2, 0.5, 1.0]}
      mu_per_mm: {description: "Extinction axis (1/mm, increasing); null: the layout's (geometric, 1-30 /mm). One path set per (t, mu) serves the whole alpha axis.", type: ["array", "null"], items: {type: number, exclusiveMinimum: 0}, minItems: 1, default: null}
      alpha: {description: "Albedo axis (increasing, in (0, 1]); null: the layout's (even in logit alpha, 0.5-0.999 demo, 0.5-0.9995 paper).", type: ["array", "null"], items: {type: number, exclusiveMinimum: 0, maximum: 1}, minItems: 1, default: null}
      paths_per_set: {description: "Fast renderer paths per path set; null: the layout's (demo 131072, paper 262144). A multiple of passes.", type: ["integer", "null"], minimum: 2, default: null}
      passes: {description: "Independent passes per path set (batch-means stderr, and the half-sample Monte Carlo floor); null: the layout's (demo 4, paper 16).", type: ["integer", "null"], minimum: 2, default: null}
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
      reflector_roughness_base: {description: "Base reflector roughness of the reflector-roughness row only; null: setup.reflector.roughness. With a Lambertian base (0) the + side compares a bare print with a coated one; e.g. 0.15 (the paper's estimate) studies the roughness of a coated reflector.", type: ["number", "null"], minimum: 0, maximum: 1, default: null}
      reflector_roughness_holds: {description: "What the reflector-roughness row holds fixed while the coating's roughness changes: measured (the print's reflectance factor in air, what a calibration finds: the base albedo under the coating is solved again at every roughness, so only the gloss changes) or base (the base albedo, so that a rougher coating also changes what the print reflects, as the study did before).", type: string, enum: [measured, base], default: measured}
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
  planning:
    description: "Planning the samples before they are printed (rule planning, results/planning/plan.md; Sect. 6): which set of two or three of the thicknesses one can fabricate makes every expected channel discriminable by the fit's flatness criterion (fit.flat) at the camera's noise, what each thickness adds, and the calibrations of the setup that matter most there (the robustness study's advice)."
    type: object
    default: {}
    additionalProperties: false
    properties:
      source: {description: "Where the expected parameters come from: 'ranges' (planning.ranges) or 'table1' (every channel of a previous measurement's results JSON, planning.table1, over its intervals).", type: string, enum: [ranges, table1], default: ranges}
      ranges:
        description: "Expected parameters when source is 'ranges': a list of {channel (a band of bands: R, G or B by default), mu_per_mm: [lo, hi] in 1/mm, alpha: [lo, hi] with hi below 1, name (optional)}; lo equal to hi gives a single point. Empty (the default): every band over planning.region. The planning grid is geometric in mu (ratio fit.flat.mu_factor) and in 1 - alpha (ratio fit.flat.coalbedo_factor) around each range's centre, so the probed neighbours are the flatness criterion's own."
        type: array
        items:
          type: object
          additionalProperties: false
          required: [channel, mu_per_mm, alpha]
          properties:
            channel: {type: string, minLength: 1}
            name: {type: ["string", "null"]}
            mu_per_mm: {type: array, minItems: 2, maxItems: 2, items: {type: number, exclusiveMinimum: 0}}
            alpha: {type: array, minItems: 2, maxItems: 2, items: {type: number, minimum: 0, exclusiveMaximum: 1}}
        default: []
      region:
        description: "The expected region of every band when planning.ranges is empty."
        type: object
        default: {}
        additionalProperties: false
        properties:
          mu_per_mm: {description: "[lo, hi] of the extinction, in 1/mm.", type: array, minItems: 2, maxItems: 2, items: {type: number, exclusiveMinimum: 0}, default: [1.0, 30.0]}
          alpha: {description: "[lo, hi] of the single-scattering albedo, hi below 1.", type: array, minItems: 2, maxItems: 2, items: {type: number, minimum: 0, exclusiveMaximum: 1}, default: [0.05, 0.999]}
      table1: {description: "The previous measurement's results JSON (results/table1.json layout) when source is 'table1': each channel's expected mu and alpha are its intervals.", type: string, default: results/table1.json}
      records: {description: "Where the records come from: 'fast' (rendered for the plan by the fast renderer at planning.thicknesses_mm over the planning grid, at planning.g) or 'dictionary' (the workflow's dictionary, results/dictionary/dictionary.zarr: its records within the ranges, its thicknesses, the g nearest to planning.g).", type: string, enum: [fast, dictionary], default: fast}
      thicknesses_mm: {description: "The sample thicknesses that can be fabricated, in mm (strictly increasing, at least two); with records 'dictionary' each must be one of grid.t_mm.", type: array, minItems: 2, items: {type: number, exclusiveMinimum: 0}, default: [0.1, 0.2, 0.5, 1.0]}
      max_thicknesses: {description: "Largest set of thicknesses considered (sets of two up to this many).", type: integer, minimum: 2, maximum: 3, default: 3}
      g: {description: "Henyey-Greenstein anisotropy the plan assumes.", type: number, exclusiveMinimum: -1, exclusiveMaximum: 1, default: 0.4}
      noise:
        description: "The camera's noise on a measured profile: per-pixel sd sqrt(sd_reflectance^2 + (sd_relative * P)^2) of a reflectance-factor profile P (after the profile stage's averaging)."
        type: object
        default: {}
        additionalProperties: false
        properties:
          sd_reflectance: {description: "Absolute per-pixel sd, in reflectance factor.", type: number, minimum: 0, default: 0.002}
          sd_relative: {description: "Per-pixel sd as a fraction of the profile's value.", type: number, minimum: 0, default: 0.0}
      paths_per_set: {description: "records 'fast': paths per path set of the plan's records (a multiple of passes).", type: integer, minimum: 2, default: 65536}
      passes: {description: "records 'fast': independent passes per path set.", type: integer, minimum: 2, default: 8}
      robustness: {description: "Rank the setup's calibrations from the robustness study's advice (results/robustness/advice.json, built when missing) at the recommended thicknesses.", type: boolean, default: true}
  setup:
    description: The virtual copy of the measurement stack, top to bottom glass slip, gel, sample, gel, reflector.
    type: object
    default: {}
    additionalProperties: false
    properties:
      glass_slip:
        description: Microscope cover slip on top of the stack (BK7).
        type: object
        default: {}
        additionalProperties: false
        properties:
          thickness_mm: {description: Thickness of the glass slip in mm., type: number, exclusiveMinimum: 0, default: 0.17}
          ior: {description: Refractive index of the glass slip., type: number, exclusiveMinimum: 1, default: 1.52}
      gel:
        description: Index-matching gel, one layer above and one below the sample.
        type: object
        default: {}
        additionalProperties: false
        properties:
          thickness_mm: {description: Thickness of each gel layer in mm (the paper does not report it; pressed out thin)., type: number, exclusiveMinimum: 0, default: 0.02}
          ior: {description: Refractive index of the gel., type: number, exclusiveMinimum: 1, default: 1.33}
      sample:
        description: The material slab (its thickness is a grid axis, its medium the fitted unknowns).
        type: object
        default: {}
        additionalProperties: false
        properties:
          ior: {description: Refractive index of the sample (the paper uses 1.5 for all materials)., type: number, exclusiveMinimum: 1, default: 1.5}
          roughness: {description: GGX roughness alpha of both sample surfaces (0 = smooth dielectric; the paper estimates 0.05)., type: number, minimum: 0, maximum: 1, default: 0.0}
      reflector:
        description: The printed black/white step-edge reflector under the stack.
        type: object
        default: {}
        additionalProperties: false
        properties:
          white_albedo: {description: "Linear albedo of the white squares (Sect. 5.2), one per band of bands (R, G, B by default); formerly white_rgb, still read with a warning.", type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 1, default: [0.985, 0.972, 0.971]}
          black_albedo: {description: "Linear albedo of the black squares (Sect. 5.2), one per band of bands (R, G, B by default); formerly black_rgb, still read with a warning.", type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 1, default: [0.024, 0.023, 0.026]}
          roughness: {description: "GGX roughness of the reflector's glossy surface (0 = an ideal Lambertian print; the paper estimates 0.15). When > 0 the print is modelled as geometry: a clear coating of coating_ior and coating_thickness_mm under a rough dielectric (GGX) interface, over the Lambertian black/white base.", type: number, minimum: 0, maximum: 1, default: 0.0}
          coating_ior: {description: Refractive index of the reflector's clear coating when roughness > 0., type: number, exclusiveMinimum: 1, default: 1.5}
          coating_thickness_mm: {description: "Thickness in mm of the reflector's clear coating (toner or varnish over the print's diffuse base) when roughness > 0; light trapped in it by total internal reflection spreads sideways over a few times this distance.", type: number, exclusiveMinimum: 0, default: 0.01}
          albedo_meaning: {description: "What white_albedo and black_albedo (or the calibration's albedos) are: 'measured' (the default), the bare print's reflectance factor in air under the setup's light and camera, as the calibration measures it (Sect. 5.2); for a glossy print (roughness > 0) the albedo of its Lambertian base under the coating is solved from it per band by rendering the bare print in air, and a value the model cannot reach stops the run before any render job. 'base': the base albedo itself, rendered as given. For a Lambertian print the two are one.", type: string, enum: [measured, base], default: measured}
          albedo_source: {description: "Where the dictionary's reflector albedos come from: 'config' (white_albedo and black_albedo above) or 'calibration' (the calibration rule's measurement of the bare reflector, Sect. 5.2; the dictionary then depends on the calibration).", type: string, enum: [config, calibration], default: config}
      illumination:
        description: Diffuse illumination at infinity. 'ring' is a band of polar angles around the camera axis, like the paper's toroidal emitter at about 45 degrees; it sends no specular reflection into the camera. 'constant' is a uniform environment.
        type: object
        default: {}
        additionalProperties: false
        properties:
          kind: {description: Illumination model., type: string, enum: [ring, constant], default: ring}
          theta_min_deg: {description: Smallest polar angle (from the camera axis) of the ring in degrees; a multiple of 0.1., type: number, minimum: 0, maximum: 90, default: 30.0}
          theta_max_deg: {description: Largest polar angle of the ring in degrees; a multiple of 0.1., type: number, minimum: 0, maximum: 90, default: 60.0}
      record:
        description: The orthographic camera's footprint; one record is a row of pixels across the edge, integrated along it.
        type: object
        default: {}
        additionalProperties: false
        properties:
          pixels: {description: Pixels across the edge in one record., type: integer, minimum: 2, default: 200}
          width_mm: {description: Width of the record across the edge in mm (centred on the edge)., type: number, exclusiveMinimum: 0, default: 10.0}
          height_mm: {description: Length along the edge over which a pixel integrates, in mm., type: number, exclusiveMinimum: 0, default: 10.0}
      uncertainty:
        description: "The setup's uncertainty budget: the standard deviation of each setup parameter that the fit takes as known. The dictionary stores every record's derivative with respect to each parameter whose sd is not 0 (the reflector albedos' always), rendered with the record's own path set; the fit adds each one to every channel's interval statistic as a low-rank covariance (derivative times sd) beside the Monte Carlo term. A parameter with sd 0 is exact and costs no render."
        type: object
        default: {}
        additionalProperties: false
        properties:
          thickness_mm: {description: "Standard deviation of each sample's thickness in mm (a micrometer's 0.01 by default); each sample's thickness is its own parameter, independent of the others. A sample sheet's thickness_sd_mm column, where given, replaces it for that sample. Its derivative costs two path sets per record's set on derivative_passes of its passes.", type: number, minimum: 0, default: 0.01}
          gel_thickness_mm: {description: "Standard deviation of the gel layers' thickness in mm (both layers move together); its derivative costs two path sets per set on derivative_passes of its passes.", type: number, minimum: 0, default: 0.0}
          gel_ior: {description: Standard deviation of the gel's refractive index; its derivative costs two path sets per set on derivative_passes of its passes., type: number, minimum: 0, default: 0.0}
          sample_ior: {description: Standard deviation of the sample's refractive index; its derivative costs two path sets per set on derivative_passes of its passes., type: number, minimum: 0, default: 0.0}
          sample_roughness: {description: "Standard deviation of the sample surfaces' GGX roughness; its derivative costs two path sets per set on derivative_passes of its passes (a one-sided difference at roughness 0).", type: number, minimum: 0, default: 0.0}
          reflector_white_albedo: {description: "Standard deviation of the white reflector albedo, one number for every band or one per band; null (the default) takes the calibration's standard error of the albedo it measured (albedo_source calibration) and 0 otherwise. Its derivative comes from the records' own paths at no render cost.", type: [number, array, "null"], minimum: 0, items: {type: number, minimum: 0}, default: null}
          reflector_black_albedo: {description: "Standard deviation of the black reflector albedo, as reflector_white_albedo.", type: [number, array, "null"], minimum: 0, items: {type: number, minimum: 0}, default: null}
          derivative_passes: {description: "How many of a path set's passes (the first ones) also trace the two sides of every geometric derivative; null (the default): an eighth of render.passes, at least 2. The derivatives are the mean over these passes (their standard error from the same passes); the albedos' use every pass. Fewer passes cost less (a geometric parameter costs 2 x derivative_passes / passes path sets per set) and give noisier derivatives, which enter the intervals multiplied by the sd.", type: ["integer", "null"], minimum: 2, default: null}
      lateral_extent_mm:
        description: Half-width of the (laterally infinite) layers in the scene, in mm.
        type: number
        exclusiveMinimum: 0
        default: 200.0
      interfaces:
        description: "How a rough interface (the reflector's coating, the sample's faces) scatters light: multiple_scattering (the default) samples the multiple-scattering Smith GGX microsurface exactly (Heitz et al. 2016's random walk, stepedge.render.microfacet), which conserves energy, so a lossless stack reflects all the light it gets; single_scattering is Mitsuba's roughdielectric, a single-scattering microfacet model that drops the light that would scatter more than once among the microfacets (19 % of it in the paper's stack), as the paper's own simulations did. Smooth interfaces are the same either way."
        type: string
        enum: [multiple_scattering, single_scattering]
        default: multiple_scattering
  grid:
    description: The dictionary's sampling of (mu, alpha, g, t) (Sect. 5.3). Each list is strictly increasing.
    type: object
    default: {}
    additionalProperties: false
    properties:
      mu_per_mm: {description: Extinction coefficients mu in 1/mm (> 0)., type: array, minItems: 1, items: {type: number, exclusiveMinimum: 0}, default: [2.0, 6.0]}
      alpha: {description: "Single-scattering albedos in [0, 1].", type: array, minItems: 1, items: {type: number, minimum: 0, maximum: 1}, default: [0.5, 0.99]}
      g: {description: "Henyey-Greenstein anisotropies in (-1, 1).", type: array, minItems: 1, items: {type: number, exclusiveMinimum: -1, exclusiveMaximum: 1}, default: [0.4]}
      t_mm: {description: "Sample thicknesses in mm (> 0); null: the thicknesses of the sample sheet (samples, column thickness_mm) as measured, so the dictionary renders each sample at its own thickness. A run without a sample sheet (samples: null) gives them here. Given, it must hold every thickness of the sheet (a sample of another thickness is refused).", type: ["array", "null"], minItems: 1, items: {type: number, exclusiveMinimum: 0}, default: null}
  cost:
    description: "What a run may cost before it warns: the workflow (snakemake -n included) and stepedge check-config print the expected jobs and core-hours of rendering the dictionary, from the renderer's measured cost per path set (fast) or per record (volpath). Changes no result."
    type: object
    default: {}
    additionalProperties: false
    properties:
      warn_core_hours: {description: "Warn before any job when rendering the dictionary is expected to take more core-hours than this (the paper's dictionary with config/paper.yaml: about 0.35).", type: number, exclusiveMinimum: 0, default: 2}
      warn_jobs: {description: "Warn before any job when the run has more jobs than this (render jobs hold render.shard_size path sets or records each).", type: integer, minimum: 1, default: 1000}
  render:
    description: How records are rendered. Everything here except shard_size and threads determines the records' bytes.
    type: object
    default: {}
    additionalProperties: false
    properties:
      variant: {description: "Mitsuba variant: llvm_ad_rgb (default, vectorised CPU), scalar_rgb (fallback) or cuda_ad_rgb.", type: string, enum: [llvm_ad_rgb, scalar_rgb, cuda_ad_rgb], default: llvm_ad_rgb}
      integrator: {description: "Renderer: fast (one path set per (t, g, mu) gives the whole alpha axis and all channels through albedo reuse and shift invariance, analytic layer planes, Mitsuba's BSDFs, medium and phase function; any reflector and sample roughness; see stepedge.render.fastpath) or volpath (Mitsuba's stock volumetric path tracer, one record at a time: the reference).", type: string, enum: [volpath, fast], default: volpath}
      spp: {description: "volpath: samples per pixel of a record (the paper used 250000).", type: integer, minimum: 1, default: 4096}
      spp_per_pass: {description: "volpath: samples per pixel traced in one pass; passes are checked for NaN samples and accumulated in float64.", type: integer, minimum: 1, default: 1024}
      max_depth: {description: "Longest path, counted as in Mitsuba's volpath: medium scattering events plus surface interactions (interfaces and reflector, the first refraction included); a path contributes only if it escapes with fewer. Both integrators.", type: integer, minimum: 2, default: 1024}
      paths_per_set: {description: "fast: paths traced per path set, i.e. per (t, g, mu) job; every path contributes to every pixel, alpha and channel, so this is roughly the volpath-equivalent samples per pixel of each record. A multiple of passes.", type: integer, minimum: 2, default: 262144}
      passes: {description: "fast: a path set is traced in this many independent passes (own seed each); the standard error comes from the spread of the pass means (batch means), so use at least 8.", type: integer, minimum: 2, default: 16}
      rr_depth: {description: "fast: Russian roulette starts after this depth, with a survival probability from the albedo-free throughput and the grid's largest albedo (independent of the record's alpha and of the reflector colour; unbiased). A value >= max_depth switches it off (as for volpath here).", type: integer, minimum: 1, default: 1000000}
      seed: {description: Base seed; each record's seed derives from it and the record's grid coordinates., type: integer, minimum: 0, maximum: 4294967295, default: 1}
      shard_size: {description: "Records per render job with volpath; path sets (t, g, mu), each the whole alpha axis, per render job with fast. Does not change the result.", type: integer, minimum: 1, default: 8}
      threads: {description: Threads of one render job (does not change the result)., type: integer, minimum: 1, default: 1}
