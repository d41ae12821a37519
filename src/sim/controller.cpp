// Navigation for the Jetbot: a small state machine per goal (turn on the spot, drive with
// heading correction, slow down near the goal, reverse briefly when no progress is made),
// on the ramped (v, omega) command, one decision per physics step.
#include <algorithm>
#include <cmath>

#include "rar/sim.hpp"

namespace rar::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;

double wrap(double a) { return std::remainder(a, 2 * kPi); }
double dist(Vec2 a, Vec2 b) { return std::hypot(a.x - b.x, a.y - b.y); }
Vec2 xy(Pose2 p) { return {p.x, p.y}; }

}  // namespace

Controller::Controller(World& world, const ControllerConfig& config)
    : world_(world), cfg_(config) {}

void Controller::command(double v, double omega) {
  // Ramp towards the request so the wheels do not slip on a step change.
  const double dt = world_.config().time_step;
  v_ += std::clamp(v - v_, -cfg_.accel * dt, cfg_.accel * dt);
  omega_ += std::clamp(omega - omega_, -cfg_.turn_accel * dt, cfg_.turn_accel * dt);
  world_.drive(v_, omega_);
}

void Controller::advance(MotionResult& r) {
  const Vec2 before = xy(world_.robot_pose());
  world_.step();
  r.path_length += dist(before, xy(world_.robot_pose()));
  r.duration += world_.config().time_step;
}

void Controller::stop(MotionResult& r) {
  // Ramp down, then let the robot settle (bounded: half a second).
  for (int i = 0; i < 240 && (v_ != 0 || omega_ != 0); ++i) {
    command(0, 0);
    advance(r);
  }
  for (int i = 0; i < 120; ++i) {
    const WheelSpeeds w = world_.wheel_rates();
    if (std::abs(w.left) < 0.05 && std::abs(w.right) < 0.05) break;
    advance(r);
  }
}

MotionResult Controller::drive(Vec2 goal, double tolerance, bool slow_down) {
  MotionResult r;
  const double vmax = world_.config().max_speed;
  const double wmax = world_.config().max_turn_rate;
  double best = dist(xy(world_.robot_pose()), goal);
  double last_progress = 0;
  double backoff_until = -1;
  bool turning = false;
  while (true) {
    const Pose2 p = world_.robot_pose();
    const double d = dist(xy(p), goal);
    if (d <= tolerance) {
      r.ok = true;
      break;
    }
    if (r.duration > cfg_.time_limit) {
      r.reason = "time limit";
      break;
    }
    if (d < best - 0.01) {
      best = d;
      last_progress = r.duration;
    }
    if (backoff_until < 0 && r.duration - last_progress > cfg_.stuck_time) {
      backoff_until = r.duration + cfg_.backoff_time;
      ++r.backoffs;
    }
    double v = 0, omega = 0;
    if (backoff_until >= 0) {
      v = -0.5 * vmax;
      if (r.duration >= backoff_until) {
        backoff_until = -1;
        last_progress = r.duration;
        best = d;
      }
    } else {
      const double err = wrap(std::atan2(goal.y - p.y, goal.x - p.x) - p.yaw);
      // Hysteresis: start turning on the spot above turn_in_place, resume driving below half.
      if (std::abs(err) > cfg_.turn_in_place) turning = true;
      if (std::abs(err) < cfg_.turn_in_place / 2) turning = false;
      omega = std::clamp(3.0 * err, -wmax, wmax);
      if (!turning) {
        const double scale = slow_down ? std::clamp(d / cfg_.slow_radius, 0.0, 1.0) : 1.0;
        v = std::max(cfg_.min_speed, vmax * scale) * std::cos(err);
      }
    }
    command(v, omega);
    advance(r);
  }
  if (slow_down || !r.ok) stop(r);
  return r;
}

MotionResult Controller::drive_to(Vec2 goal) { return drive(goal, cfg_.goal_tolerance, true); }

MotionResult Controller::follow(const std::vector<Vec2>& waypoints) {
  MotionResult total;
  total.ok = true;
  for (std::size_t i = 0; i < waypoints.size(); ++i) {
    const bool last = i + 1 == waypoints.size();
    const MotionResult r =
        drive(waypoints[i], last ? cfg_.goal_tolerance : cfg_.waypoint_tolerance, last);
    total.path_length += r.path_length;
    total.duration += r.duration;
    total.backoffs += r.backoffs;
    if (!r.ok) {
      total.ok = false;
      total.reason = r.reason + " on the way to waypoint " + std::to_string(i);
      break;
    }
  }
  return total;
}

MotionResult Controller::face(Vec2 point) {
  MotionResult r;
  const double wmax = world_.config().max_turn_rate;
  while (true) {
    const Pose2 p = world_.robot_pose();
    const double err = wrap(std::atan2(point.y - p.y, point.x - p.x) - p.yaw);
    if (std::abs(err) <= cfg_.heading_tolerance) {
      r.ok = true;
      break;
    }
    if (r.duration > cfg_.time_limit) {
      r.reason = "time limit";
      break;
    }
    const double w = std::clamp(3.0 * err, -wmax, wmax);
    command(0, std::copysign(std::max(std::abs(w), 0.15), err));
    advance(r);
  }
  stop(r);
  // Stopping can overshoot a little; one slow correction if it left the tolerance.
  const Pose2 p = world_.robot_pose();
  if (std::abs(wrap(std::atan2(point.y - p.y, point.x - p.x) - p.yaw)) > 2 * cfg_.heading_tolerance)
    r.ok = false, r.reason = "heading overshoot";
  return r;
}

MotionResult Controller::reverse(double distance) {
  MotionResult r;
  const Vec2 start = xy(world_.robot_pose());
  while (dist(start, xy(world_.robot_pose())) < distance) {
    if (r.duration > cfg_.time_limit) {
      r.reason = "time limit";
      stop(r);
      return r;
    }
    command(-0.5 * world_.config().max_speed, 0);
    advance(r);
  }
  r.ok = true;
  stop(r);
  return r;
}

std::vector<Vec2> Controller::plan_path(Vec2 from, Vec2 to) const {
  const WorldConfig& c = world_.config();
  const Vec2 o = c.assembly_centre;
  const double af = std::atan2(from.y - o.y, from.x - o.x);
  const double at = std::atan2(to.y - o.y, to.x - o.x);
  const double rf = dist(from, o);
  const double delta = wrap(at - af);
  if (rf < 0.3 || dist(to, o) < 0.3 || std::abs(delta) < 0.15) return {to};
  std::vector<Vec2> path;
  const double R = c.transit_radius;
  const int arcs = std::max(1, static_cast<int>(std::ceil(std::abs(delta) / 0.3)));
  for (int k = 0; k <= arcs; ++k) {
    const double a = af + delta * k / arcs;
    path.push_back({o.x + R * std::cos(a), o.y + R * std::sin(a)});
  }
  path.push_back(to);
  return path;
}

}  // namespace rar::sim
