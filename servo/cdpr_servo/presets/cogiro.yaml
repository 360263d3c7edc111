name: cogiro
description: LIRMM/Tecnalia CoGiRo (CASPR geometry). Cable data and inertia are assumptions.
cables:
- A_base:
  - -7.1775
  - -5.4361
  - 5.3911
  B_platform:
  - 0.5032
  - -0.4928
  - 0.0
- A_base:
  - -7.4594
  - -5.1504
  - 5.3999
  B_platform:
  - -0.5097
  - 0.3508
  - 0.9976
- A_base:
  - -7.3911
  - 5.194
  - 5.3976
  B_platform:
  - -0.5032
  - -0.27
  - 0.0
- A_base:
  - -7.1026
  - 5.4753
  - 5.4094
  B_platform:
  - 0.496
  - 0.3561
  - 0.9996
- A_base:
  - 7.2398
  - 5.3759
  - 5.4093
  B_platform:
  - -0.5032
  - 0.4928
  - 0.0
- A_base:
  - 7.5208
  - 5.0851
  - 5.42
  B_platform:
  - 0.4998
  - -0.3404
  - 0.9991
- A_base:
  - 7.4461
  - -5.2539
  - 5.3874
  B_platform:
  - 0.5021
  - 0.275
  - -0.0007
- A_base:
  - 7.1608
  - -5.5342
  - 5.3973
  B_platform:
  - -0.5045
  - -0.3463
  - 0.9976
platform:
  mass_kg: 91.058
  com_platform:
  - -0.034
  - -0.013
  - 0.264
  inertia:
  - - 12.0
    - 0.0
    - 0.0
  - - 0.0
    - 12.0
    - 0.0
  - - 0.0
    - 0.0
    - 14.0
cable:
  rho0_kg_per_m: 0.1
  EA_N: 1000000.0
  diameter_m: 0.006
drum_radius_m: 0.1
tension_limits_N:
- 100.0
- 5000.0
T_platform_target:
- - 1.0
  - 0.0
  - 0.0
  - 0.0
- - 0.0
  - 1.0
  - 0.0
  - 0.0
- - 0.0
  - 0.0
  - 1.0
  - 0.0
- - 0.0
  - 0.0
  - 0.0
  - 1.0
home_pose:
  position_m:
  - 0.0
  - 0.0
  - 1.5
  rotvec_rad:
  - 0
  - 0
  - 0
T_base_task:
- - 1.0
  - 0.0
  - 0.0
  - 0.0
- - 0.0
  - 1.0
  - 0.0
  - 0.0
- - 0.0
  - 0.0
  - 1.0
  - 1.5
- - 0.0
  - 0.0
  - 0.0
  - 1.0
