# OpenSim example gait trial (opensim-models Pipelines/Gait2354_Simbody/subject01_walk1.trc): 41 markers,
# labels as in the TRC. ballistic-import rotates the TRC's Y-up frame to z up: (x, y, z) = (X, -Z, Y).
# The walking trial has no knee or ankle markers (only thigh/shank/foot clusters), so:
#   hip   - Harrington et al. (2007) regression (pelvic width and depth only; no leg length is known):
#           harrington_hip(L.ASIS, R.ASIS, V.Sacral, V.Sacral) (V.Sacral stands for both PSIS);
#   knee  - mid-epicondyle point rigidly attached to the thigh (Thigh.Upper/Front/Rear + hip centre),
#           ankle - mid-malleolus point rigidly attached to the foot (Heel, Midfoot.Sup, Midfoot.Lat,
#           Toe.Tip): affine(...) weights calibrated on subject01_static.trc (which has Knee.Lat/Med and
#           Ankle.Lat/Med), calibrated anatomical landmarks after Cappozzo et al. (1995). SUBJECT-SPECIFIC:
#           valid for this subject's marker placement only.
#   foot  - Heel -> Toe.Tip; HAT mid-hip -> mid-acromion (the de Leva HAT COM fraction of hip -> shoulder applies).
/**:
  ros__parameters:
    markers:
      set_name: opensim_gait2354
      names: [R.ASIS, L.ASIS, V.Sacral,
              R.Thigh.Upper, R.Thigh.Front, R.Thigh.Rear, L.Thigh.Upper, L.Thigh.Front, L.Thigh.Rear,
              R.Shank.Upper, R.Shank.Front, R.Shank.Rear, L.Shank.Upper, L.Shank.Front, L.Shank.Rear,
              R.Heel, R.Midfoot.Sup, R.Midfoot.Lat, R.Toe.Tip, L.Heel, L.Midfoot.Sup, L.Midfoot.Lat, L.Toe.Tip,
              Sternum, R.Acromium, L.Acromium, R.Bicep, L.Bicep, R.Elbow, L.Elbow,
              R.Wrist.Med, R.Wrist.Lat, L.Wrist.Med, L.Wrist.Lat,
              R.Toe.Lat, R.Toe.Med, L.Toe.Lat, L.Toe.Med, R.Temple, L.Temple, Top.Head]
      points:
        hip_l: "harrington_hip(L.ASIS, R.ASIS, V.Sacral, V.Sacral, left)"
        hip_r: "harrington_hip(L.ASIS, R.ASIS, V.Sacral, V.Sacral, right)"
        knee_l: "affine(L.Thigh.Upper, L.Thigh.Front, L.Thigh.Rear, hip_l, -2.6923, -0.0777, 3.2542)"
        knee_r: "affine(R.Thigh.Upper, R.Thigh.Front, R.Thigh.Rear, hip_r, -3.0608, -0.0363, 3.3210)"
        ankle_l: "affine(L.Heel, L.Midfoot.Sup, L.Midfoot.Lat, L.Toe.Tip, -0.2861, 1.6431, 0.7739)"
        ankle_r: "affine(R.Heel, R.Midfoot.Sup, R.Midfoot.Lat, R.Toe.Tip, -0.6126, 1.6762, 0.9689)"
        heel_l: L.Heel
        toe_l: L.Toe.Tip
        heel_r: R.Heel
        toe_r: R.Toe.Tip
        mid_hip: "mean(hip_l, hip_r)"
        mid_shoulder: "mean(L.Acromium, R.Acromium)"
      segments:           # [origin, end]; COM = origin + com_fraction * (end - origin)
        hat: [mid_hip, mid_shoulder]
        thigh_l: [hip_l, knee_l]
        shank_l: [knee_l, ankle_l]
        foot_l: [heel_l, toe_l]
        thigh_r: [hip_r, knee_r]
        shank_r: [knee_r, ankle_r]
        foot_r: [heel_r, toe_r]
