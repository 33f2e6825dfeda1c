/**:
  ros__parameters:
    subject_id: synthetic
    body_mass_kg: 70.0
    height_m: 1.75
    events:
      on_fraction: 0.05
      off_fraction: 0.03
      kinematic_max_disagreement_s: 0.2
