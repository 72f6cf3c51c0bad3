# Parameters of the residential energy system (docs/model.md); every default of model.md.
# A per-home field takes one value or a list of n_homes values, e.g. system.ev.e_capacity_kwh=[39,60,0].
# n_homes is set at the top level of each job's config.
dt_h: 1.0
ev:
  e_capacity_kwh: 39.0
  soc_initial_pu: 1.0
  soc_min_pu: 0.1
  p_charge_max_kw: 6.6
  p_discharge_max_kw: 7.0
  eta_charge: 0.93274
  eta_discharge: 0.93274
building:
  has_heating: true
  floor_area_m2: 96.0
  storey_height_m: 2.4
  wall_area_m2: 69.7
  window_area_m2: 21.56
  door_area_m2: 2.8
  u_wall_w_per_m2k: 1.0
  u_window_w_per_m2k: 3.9
  window_extra_resistance_m2k_per_w: 0.04
  u_roof_w_per_m2k: 1.1
  u_ground_w_per_m2k: 1.2
  ground_loss_share_pu: 0.5
  mass_area_factor: 2.5
  c_mass_j_per_m2k: 165000.0
  total_area_factor: 4.5
  h_is_w_per_m2k: 3.45
  h_ms_w_per_m2k: 9.1
  air_changes_per_h: 1.0
  air_heat_capacity_wh_per_m3k: 0.34
  internal_gains_w_per_m2: 3.5
  internal_gains_air_share_pu: 0.5
  cop: 3.0
  t_mass_initial_degc: 16.0
comfort:
  t_required_high_degc: 20.0
  t_required_low_degc: 16.0
  high_periods_h:
  - - 7.0
    - 10.0
  - - 17.0
    - 22.0
  t_lower_offset_k: -2.0
  t_upper_offset_k: 2.0
  preheat_window_h: 5.0
flex:
  flexible_share_pu: 0.1
  window_h: 5.0
pv:
  p_peak_kwp: 2.5
grid:
  scc_gbp_per_tco2: 70.0
  c_distribution_gbp_per_kwh: 0.01
  c_storage_gbp_per_kwh: 0.0152
  eps_grid_per_kwh: 4.877e-07
