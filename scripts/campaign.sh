#!/usr/bin/env bash
# Dispersion campaign: N seeded dispersed flights of a maneuver per controller mode, on Dask.
#
#   scripts/campaign.sh CONFIG --samples N [--seed S] [--modes none,lqr,lqr_replan]
#                       [--scheduler ADDRESS] [--workers W] [--dds K] [--name NAME]
#                       [--out DIR] [name:=value ...]
#
# CONFIG       a maneuver file (config/deploy.yaml, ...), read after the formation.yaml
#              beside it (config/formation.yaml); its plan is made once and shared
# --samples    dispersed samples per mode (each mode flies the same N worlds)
# --seed       campaign seed (default 1): the same seed gives the same rows on any number
#              of workers
# --modes      none (Eq. 22 alone), lqr (with the libration feedback), lqr_replan (lqr and
#              a replan every 285 s); default all three
# --scheduler  an existing Dask scheduler (tcp://host:8786); default an embedded
#              LocalCluster with one worker process per core (--workers to choose)
# --dds        also fly the first K samples of each mode through the nodes over DDS and
#              compare with the offline flights (exit 1 when one disagrees)
# name:=value  dispersions (1 sigma): mass_sigma, tension_scale_sigma,
#              tension_bias_sigma_n, tension_noise, initial_angle_sigma_deg,
#              initial_rate_sigma, initial_length_sigma, initial_length_rate_sigma,
#              angle_noise_deg, rate_noise_deg_s, length_noise_m, length_rate_noise_m_s;
#              the orbit of every sample (not drawn): eccentricity, start_true_anomaly_deg;
#              the feedback modes' law: estimator:=, guard:= (true or false; default as
#              the configuration's controller flies: on in the shipped config),
#              declare_lag:=true; any other name is a planner parameter (spin_rate:=5.0)
# Output (default results/campaign/<NAME or config name>/): rows.csv and rows.parquet
# (one row per sample and mode, streamed as they come), summary.json, end_error_cdf.png,
# spin_rates.png and report.md.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
tf_help_if_asked "$0" "$@"
tf_ensure_setup
tf_activate
exec python -m tether_formation.tools.campaign_cli "$@"
