$schema: "https://json-schema.org/draft/2020-12/schema"
title: stepedge configuration
description: >
  Everything that determines a stepedge run: the virtual measurement setup (Sect. 4.1, 5.1, 5.2 of
  Elek et al. 2021), the dictionary grid (Sect. 5.3) and how it is rendered. Lengths in millimetres.
type: object
additionalProperties: false
properties:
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
          white_rgb: {description: Linear RGB albedo of the white squares (Sect. 5.2)., type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 3, maxItems: 3, default: [0.985, 0.972, 0.971]}
          black_rgb: {description: Linear RGB albedo of the black squares (Sect. 5.2)., type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 3, maxItems: 3, default: [0.024, 0.023, 0.026]}
          roughness: {description: GGX roughness of the reflector's glossy coating (0 = ideal Lambertian; the paper estimates 0.15)., type: number, minimum: 0, maximum: 1, default: 0.0}
          coating_ior: {description: Refractive index of the reflector's glossy coating when roughness > 0., type: number, exclusiveMinimum: 1, default: 1.5}
          calibration: {description: "Path of a calibration JSON (written by the calibration rule) whose reflector albedos replace white_rgb and black_rgb; null to use the values above.", type: ["string", "null"], default: null}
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
      lateral_extent_mm:
        description: Half-width of the (laterally infinite) layers in the scene, in mm.
        type: number
        exclusiveMinimum: 0
        default: 200.0
  grid:
    description: The dictionary's sampling of (mu, alpha, g, t) (Sect. 5.3). Each list is strictly increasing.
    type: object
    default: {}
    additionalProperties: false
    properties:
      mu_per_mm: {description: Extinction coefficients mu in 1/mm (> 0)., type: array, minItems: 1, items: {type: number, exclusiveMinimum: 0}, default: [2.0, 6.0]}
      alpha: {description: "Single-scattering albedos in [0, 1].", type: array, minItems: 1, items: {type: number, minimum: 0, maximum: 1}, default: [0.5, 0.99]}
      g: {description: "Henyey-Greenstein anisotropies in (-1, 1).", type: array, minItems: 1, items: {type: number, exclusiveMinimum: -1, exclusiveMaximum: 1}, default: [0.4]}
      t_mm: {description: Sample thicknesses in mm (> 0)., type: array, minItems: 1, items: {type: number, exclusiveMinimum: 0}, default: [0.5, 1.0]}
  render:
    description: How records are rendered. Everything here except shard_size and threads determines the records' bytes.
    type: object
    default: {}
    additionalProperties: false
    properties:
      variant: {description: "Mitsuba variant: llvm_ad_rgb (default, vectorised CPU), scalar_rgb (fallback) or cuda_ad_rgb.", type: string, enum: [llvm_ad_rgb, scalar_rgb, cuda_ad_rgb], default: llvm_ad_rgb}
      integrator: {description: "Renderer: volpath (Mitsuba's stock volumetric path tracer, the reference).", type: string, enum: [volpath], default: volpath}
      spp: {description: Samples per pixel of a record (the paper used 250000)., type: integer, minimum: 1, default: 4096}
      spp_per_pass: {description: Samples per pixel traced in one pass; passes are checked for NaN samples and accumulated in float64., type: integer, minimum: 1, default: 1024}
      max_depth: {description: Longest path in scattering events plus surface interactions; Russian roulette is off., type: integer, minimum: 2, default: 1024}
      seed: {description: Base seed; each record's seed derives from it and the record's grid coordinates., type: integer, minimum: 0, maximum: 4294967295, default: 1}
      shard_size: {description: Records per render job (does not change the result)., type: integer, minimum: 1, default: 8}
      threads: {description: Threads of one render job (does not change the result)., type: integer, minimum: 1, default: 1}
