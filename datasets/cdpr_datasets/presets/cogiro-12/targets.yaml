boards:
- name: plat_px
  type: charuco
  squares: [3, 3]
  square_m: 0.33
  marker_m: 0.26
  dictionary: DICT_4X4_1000
  legacy: false
  first_marker_id: 0
- name: plat_py
  type: charuco
  squares: [3, 3]
  square_m: 0.33
  marker_m: 0.26
  dictionary: DICT_4X4_1000
  legacy: false
  first_marker_id: 4
- name: plat_mx
  type: charuco
  squares: [3, 3]
  square_m: 0.33
  marker_m: 0.26
  dictionary: DICT_4X4_1000
  legacy: false
  first_marker_id: 8
- name: plat_my
  type: charuco
  squares: [3, 3]
  square_m: 0.33
  marker_m: 0.26
  dictionary: DICT_4X4_1000
  legacy: false
  first_marker_id: 12
- name: plat_top
  type: charuco
  squares: [3, 3]
  square_m: 0.33
  marker_m: 0.26
  dictionary: DICT_4X4_1000
  legacy: false
  first_marker_id: 16
- name: floor0
  type: charuco
  squares: [6, 4]
  square_m: 0.25
  marker_m: 0.19
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 20
- name: floor1
  type: charuco
  squares: [6, 4]
  square_m: 0.25
  marker_m: 0.19
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 32
- name: floor2
  type: charuco
  squares: [6, 4]
  square_m: 0.25
  marker_m: 0.19
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 44
- name: floor3
  type: charuco
  squares: [6, 4]
  square_m: 0.25
  marker_m: 0.19
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 56
- name: pulley0
  type: charuco
  squares: [5, 4]
  square_m: 0.12
  marker_m: 0.09
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 68
- name: pulley1
  type: charuco
  squares: [5, 4]
  square_m: 0.12
  marker_m: 0.09
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 78
- name: pulley2
  type: charuco
  squares: [5, 4]
  square_m: 0.12
  marker_m: 0.09
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 88
- name: pulley3
  type: charuco
  squares: [5, 4]
  square_m: 0.12
  marker_m: 0.09
  dictionary: DICT_5X5_1000
  legacy: false
  first_marker_id: 98
- name: wand
  type: charuco
  squares: [10, 8]
  square_m: 0.1
  marker_m: 0.075
  dictionary: DICT_4X4_1000
  legacy: false
  first_marker_id: 20
platform:
- board: plat_px
  T_platform_board:
  - [0.0, 0.0, -1.0, 0.51]
  - [1.0, 0.0, -0.0, -0.495]
  - [0.0, -1.0, -0.0, 0.995]
  - [0.0, 0.0, 0.0, 1.0]
- board: plat_py
  T_platform_board:
  - [-1.0, 0.0, -0.0, 0.495]
  - [0.0, 0.0, -1.0, 0.5]
  - [0.0, -1.0, -0.0, 0.995]
  - [0.0, 0.0, 0.0, 1.0]
- board: plat_mx
  T_platform_board:
  - [0.0, -0.0, 1.0, -0.51]
  - [-1.0, -0.0, -0.0, 0.495]
  - [0.0, -1.0, -0.0, 0.995]
  - [0.0, 0.0, 0.0, 1.0]
- board: plat_my
  T_platform_board:
  - [1.0, 0.0, -0.0, -0.495]
  - [0.0, 0.0, 1.0, -0.5]
  - [0.0, -1.0, -0.0, 0.995]
  - [0.0, 0.0, 0.0, 1.0]
- board: plat_top
  T_platform_board:
  - [1.0, 0.0, -0.0, -0.495]
  - [0.0, -1.0, -0.0, 0.495]
  - [0.0, 0.0, -1.0, 1.0]
  - [0.0, 0.0, 0.0, 1.0]
fixed:
- board: floor0
  T_base_board:
  - [0.9848077530122081, 0.17364817766693036, -0.0, -3.325429903592621]
  - [0.17364817766693036, -0.9848077530122081, -0.0, -1.1378322567440937]
  - [0.0, 0.0, -1.0, 0.003]
  - [0.0, 0.0, 0.0, 1.0]
- board: floor1
  T_base_board:
  - [0.9063077870366499, -0.42261826174069944, -0.0, 2.0315782905928623]
  - [-0.42261826174069944, -0.9063077870366499, -0.0, -1.0298824101761506]
  - [0.0, 0.0, -1.0, 0.003]
  - [0.0, 0.0, 0.0, 1.0]
- board: floor2
  T_base_board:
  - [0.7660444431189781, 0.6427876096865394, -0.0, 1.304072862817497]
  - [0.6427876096865394, -0.7660444431189781, -0.0, 1.9009315142945846]
  - [0.0, 0.0, -1.0, 0.003]
  - [0.0, 0.0, 0.0, 1.0]
- board: floor3
  T_base_board:
  - [0.17364817766693041, 0.984807753012208, -0.0, -3.422640009756302]
  - [0.984807753012208, -0.17364817766693041, -0.0, 1.0482182740743091]
  - [0.0, 0.0, -1.0, 0.003]
  - [0.0, 0.0, 0.0, 1.0]
- board: pulley0
  T_base_board:
  - [0.7578432628448634, -0.6199629070705639, -0.2032721889911826, -7.108648613072273]
  - [0.5428022939860117, 0.4262518586087811, 0.7236539384789413, -4.123621930465514]
  - [-0.3619934510515003, -0.6587528723953889, 0.6595493874659045, 5.3994922455516985]
  - [0.0, 0.0, 0.0, 1.0]
- board: pulley1
  T_base_board:
  - [0.7520309106675984, 0.6263300102478799, -0.2053295586693577, -7.336855479621177]
  - [-0.5493760763650317, 0.4234958948452221, -0.7203035150316897, 3.9640553890387324]
  - [-0.36419148276452795, 0.654493655669889, 0.6625727270040923, 5.091622792245184]
  - [0.0, 0.0, 0.0, 1.0]
- board: pulley2
  T_base_board:
  - [-0.7630949431842264, 0.6151110211400471, 0.19830415870251072, 7.1587155301979575]
  - [-0.5345817991116937, -0.42832131269421125, -0.7285349361220863, 4.0614500049087034]
  - [-0.36319197092607497, -0.6619511196183265, 0.65567698410946, 5.412589319540212]
  - [0.0, 0.0, 0.0, 1.0]
- board: pulley3
  T_base_board:
  - [-0.7521078408530635, -0.6251264207796929, 0.20868817352814562, 7.397306377766458]
  - [0.5517126951026853, -0.42402039735573605, 0.7182059625823328, -4.0244910776184515]
  - [-0.3604814805088806, 0.6553042504588645, 0.6637992479211402, 5.084838215729445]
  - [0.0, 0.0, 0.0, 1.0]
