# The study's 14-marker sagittal set (paper section 3.2, Fig. 3): ear, acromion, greater
# trochanter (= hip joint), lateral femoral epicondyle (= knee joint), lateral malleolus
# (= ankle joint), heel and 5th metatarsal head, left and right.
/**:
  ros__parameters:
    markers:
      set_name: sagittal14
      names: [L_EAR, L_SHO, L_GTR, L_KNE, L_ANK, L_HEE, L_TOE,
              R_EAR, R_SHO, R_GTR, R_KNE, R_ANK, R_HEE, R_TOE]
      points:
        hip_l: L_GTR
        knee_l: L_KNE
        ankle_l: L_ANK
        heel_l: L_HEE
        toe_l: L_TOE
        hip_r: R_GTR
        knee_r: R_KNE
        ankle_r: R_ANK
        heel_r: R_HEE
        toe_r: R_TOE
        mid_hip: "mean(L_GTR, R_GTR)"
        mid_shoulder: "mean(L_SHO, R_SHO)"
      segments:           # [origin, end]; COM = origin + com_fraction * (end - origin)
        hat: [mid_hip, mid_shoulder]
        thigh_l: [hip_l, knee_l]
        shank_l: [knee_l, ankle_l]
        foot_l: [heel_l, toe_l]
        thigh_r: [hip_r, knee_r]
        shank_r: [knee_r, ankle_r]
        foot_r: [heel_r, toe_r]
