// Replays a recorded log through nav2_amcl's own filter code (pf/, map/, the likelihood-field
// laser models and the motion models of a navigation2 checkout), following the order of
// AmclNode::laserReceived: first scan integrated without motion, then on each scan the
// update trigger (shouldUpdateFilter), the motion model, the laser model, resampling every
// resample_interval-th update and the mean of the heaviest cluster (getMaxWeightHyp).
// Written for lmplace's benchmarks/nav2_tracking.py --nav2-source (see docs/localization.md);
// it contains no nav2 code, it links against it. ROS is not needed.
//
// usage: nav2_amcl_replay INPUT SEED > OUTPUT
// INPUT (text, whitespace separated):
//   map  size_x size_y resolution origin_x origin_y  then size_x*size_y OccupancyGrid values
//        (0 free, 100 occupied, -1 unknown; row 0 = the grid's bottom row, as nav_msgs)
//   params alpha1..alpha5 z_hit z_rand sigma_hit laser_likelihood_max_dist max_beams
//          min_particles max_particles pf_err pf_z update_min_d update_min_a
//          resample_interval recovery_alpha_slow recovery_alpha_fast laser_model(0 lf, 1 prob)
//          robot_model(0 diff, 1 omni)
//   init  x y theta var_x var_y var_theta
//   laser range_count angle_min angle_increment range_max range_min laser_x laser_y
//   scans T, then T lines: odom_x odom_y odom_theta range_0 ... (inf/nan allowed)
// OUTPUT: one line per scan: index updated x y theta samples clusters
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "nav2_amcl/angleutils.hpp"
#include "nav2_amcl/map/map.hpp"
#include "nav2_amcl/motion_model/differential_motion_model.hpp"
#include "nav2_amcl/motion_model/omni_motion_model.hpp"
#include "nav2_amcl/pf/pf.hpp"
#include "nav2_amcl/sensors/laser/laser.hpp"

static map_t * g_map = nullptr;
static std::vector<std::pair<int, int>> g_free;

static pf_vector_t uniform_free_pose(void *)
{
  // the node's NEW_UNIFORM_SAMPLING generator: a free cell, a uniform heading
  auto c = g_free[static_cast<size_t>(drand48() * g_free.size())];
  pf_vector_t p;
  p.v[0] = MAP_WXGX(g_map, c.first);
  p.v[1] = MAP_WYGY(g_map, c.second);
  p.v[2] = drand48() * 2 * M_PI - M_PI;
  return p;
}

static double read_double(std::istream & in)
{
  std::string s;
  in >> s;
  return std::strtod(s.c_str(), nullptr);  // accepts inf and nan
}

int main(int argc, char ** argv)
{
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s INPUT SEED\n", argv[0]);
    return 2;
  }
  std::ifstream in(argv[1]);
  std::string tag;
  in >> tag;  // map
  int sx, sy;
  double res, ox, oy;
  in >> sx >> sy >> res >> ox >> oy;
  g_map = map_alloc();
  g_map->size_x = sx;
  g_map->size_y = sy;
  g_map->scale = res;
  g_map->origin_x = ox + (sx / 2) * res;  // AmclNode::convertMap
  g_map->origin_y = oy + (sy / 2) * res;
  g_map->cells = static_cast<map_cell_t *>(std::malloc(sizeof(map_cell_t) * sx * sy));
  for (int i = 0; i < sx * sy; i++) {
    int v;
    in >> v;
    g_map->cells[i].occ_state = v == 0 ? -1 : (v == 100 ? +1 : 0);
    if (v == 0) {g_free.emplace_back(i % sx, i / sx);}
  }
  in >> tag;  // params
  double a[5], z_hit, z_rand, sigma_hit, max_dist, pf_err, pf_z, d_thresh, a_thresh, rs, rf;
  int max_beams, min_p, max_p, resample_interval, laser_model, robot_model;
  for (double & x : a) {in >> x;}
  in >> z_hit >> z_rand >> sigma_hit >> max_dist >> max_beams >> min_p >> max_p >> pf_err >>
  pf_z >> d_thresh >> a_thresh >> resample_interval >> rs >> rf >> laser_model >> robot_model;
  in >> tag;  // init
  pf_vector_t mean = pf_vector_zero();
  pf_matrix_t cov = pf_matrix_zero();
  in >> mean.v[0] >> mean.v[1] >> mean.v[2] >> cov.m[0][0] >> cov.m[1][1] >> cov.m[2][2];
  in >> tag;  // laser
  int n;
  double angle_min, angle_inc, range_max, range_min, lx, ly;
  in >> n >> angle_min >> angle_inc >> range_max >> range_min >> lx >> ly;
  in >> tag;  // scans
  int T;
  in >> T;

  pf_t * pf = pf_alloc(min_p, max_p, rs, rf, uniform_free_pose);
  pf->pop_err = pf_err;
  pf->pop_z = pf_z;
  pf_init(pf, mean, cov);
  // after pf_init: its Gaussian (pf_pdf_gaussian_alloc) reseeds drand48 with a counter, so a
  // seed set before it would not change the run (the node's random_seed has that effect too)
  srand48(static_cast<int>(std::atoi(argv[2])));

  std::unique_ptr<nav2_amcl::MotionModel> motion;
  if (robot_model == 0) {
    motion = std::make_unique<nav2_amcl::DifferentialMotionModel>();
  } else {
    motion = std::make_unique<nav2_amcl::OmniMotionModel>();
  }
  motion->initialize(a[0], a[1], a[2], a[3], a[4]);
  std::unique_ptr<nav2_amcl::Laser> laser;
  if (laser_model == 0) {
    laser = std::make_unique<nav2_amcl::LikelihoodFieldModel>(
      z_hit, z_rand, sigma_hit, max_dist, max_beams, g_map);
  } else {
    laser = std::make_unique<nav2_amcl::LikelihoodFieldModelProb>(
      z_hit, z_rand, sigma_hit, max_dist, false, 0.5, 0.3, 0.9, max_beams, g_map);
  }
  pf_vector_t laser_pose = pf_vector_zero();
  laser_pose.v[0] = lx;
  laser_pose.v[1] = ly;
  laser->SetLaserPose(laser_pose);

  bool pf_init = false;
  pf_vector_t pf_odom_pose = pf_vector_zero();
  int resample_count = 0;
  std::vector<double> ranges(n);
  for (int t = 0; t < T; t++) {
    pf_vector_t pose;
    pose.v[0] = read_double(in);
    pose.v[1] = read_double(in);
    pose.v[2] = read_double(in);
    for (int i = 0; i < n; i++) {ranges[i] = read_double(in);}
    bool update = false;
    if (!pf_init) {
      pf_odom_pose = pose;
      pf_init = true;
      update = true;
      resample_count = 0;
    } else {
      pf_vector_t delta;
      delta.v[0] = pose.v[0] - pf_odom_pose.v[0];
      delta.v[1] = pose.v[1] - pf_odom_pose.v[1];
      delta.v[2] = nav2_amcl::angleutils::angle_diff(pose.v[2], pf_odom_pose.v[2]);
      update = std::fabs(delta.v[0]) > d_thresh || std::fabs(delta.v[1]) > d_thresh ||
        std::fabs(delta.v[2]) > a_thresh;
      if (update) {motion->odometryUpdate(pf, pose, delta);}
    }
    bool resampled = false;
    if (update) {
      // AmclNode::updateFilter, for a laser mounted upright
      nav2_amcl::LaserData ldata;
      ldata.laser = laser.get();
      ldata.range_count = n;
      ldata.range_max = range_max;
      ldata.ranges = new double[n][2];
      for (int i = 0; i < n; i++) {
        ldata.ranges[i][0] = ranges[i] <= range_min ? range_max : ranges[i];
        ldata.ranges[i][1] = angle_min + i * angle_inc;
      }
      laser->sensorUpdate(pf, &ldata);
      pf_odom_pose = pose;
      if (!(++resample_count % resample_interval)) {
        pf_update_resample(pf, g_map);
        resampled = true;
      }
    }
    (void)resampled;
    // AmclNode::getMaxWeightHyp: the mean of the heaviest cluster
    pf_sample_set_t * set = pf->sets + pf->current_set;
    double best_w = 0.0;
    pf_vector_t best = pf_vector_zero();
    for (int c = 0; c < set->cluster_count; c++) {
      double w;
      pf_vector_t m;
      pf_matrix_t cv;
      if (pf_get_cluster_stats(pf, c, &w, &m, &cv) && w > best_w) {
        best_w = w;
        best = m;
      }
    }
    std::printf("%d %d %.6f %.6f %.6f %d %d\n", t, update ? 1 : 0, best.v[0], best.v[1],
      best.v[2], set->sample_count, set->cluster_count);
  }
  pf_free(pf);
  return 0;
}
