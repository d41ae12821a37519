// Physics and control of the simulated Jetbot: wheel relation, navigation, gripper.
#include <gtest/gtest.h>

#include <cmath>

#include "rar/sim.hpp"

namespace rar::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

TEST(WheelSpeeds, DifferentialDriveRelationIsExact) {
  for (double v : {-0.3, 0.0, 0.25}) {
    for (double w : {-2.0, 0.0, 1.5}) {
      const WheelSpeeds s = wheel_speeds(v, w);
      EXPECT_DOUBLE_EQ(s.right, (2 * v + w * kWheelBase) / (2 * kWheelRadius));
      EXPECT_DOUBLE_EQ(s.left, (2 * v - w * kWheelBase) / (2 * kWheelRadius));
      // And back: v = r (wR + wL) / 2, omega = r (wR - wL) / L.
      EXPECT_NEAR(kWheelRadius * (s.right + s.left) / 2, v, 1e-12);
      EXPECT_NEAR(kWheelRadius * (s.right - s.left) / kWheelBase, w, 1e-12);
    }
  }
}

TEST(World, DriveSetsMotorsByTheRelationAndClampsToLimits) {
  WorldConfig c;
  c.parts = 3;
  c.max_speed = 0.2;
  c.max_turn_rate = 1.0;
  World world(c);
  WheelSpeeds s = world.drive(0.1, 0.5);
  EXPECT_DOUBLE_EQ(s.right, wheel_speeds(0.1, 0.5).right);
  EXPECT_DOUBLE_EQ(world.wheel_targets().left, wheel_speeds(0.1, 0.5).left);
  s = world.drive(5.0, -9.0);  // both beyond the limits
  EXPECT_DOUBLE_EQ(s.left, wheel_speeds(0.2, -1.0).left);
  EXPECT_DOUBLE_EQ(s.right, wheel_speeds(0.2, -1.0).right);
}

TEST(World, WheelsReachCommandedSpeedAndRobotMovesForward) {
  WorldConfig c;
  c.parts = 2;
  World world(c);
  const Pose2 start = world.robot_pose();
  world.drive(0.2, 0.0);
  world.step(240);
  const WheelSpeeds target = world.wheel_targets(), rate = world.wheel_rates();
  EXPECT_NEAR(rate.left, target.left, 0.05 * std::abs(target.left));
  EXPECT_NEAR(rate.right, target.right, 0.05 * std::abs(target.right));
  const Pose2 end = world.robot_pose();
  // About 0.2 m/s for 1 s along the starting heading, little sideways drift.
  const double forward =
      (end.x - start.x) * std::cos(start.yaw) + (end.y - start.y) * std::sin(start.yaw);
  EXPECT_GT(forward, 0.15);
  EXPECT_LT(forward, 0.22);
  EXPECT_NEAR(end.yaw, start.yaw, 0.02);
}

TEST(World, TurnsCounterClockwiseForPositiveOmega) {
  WorldConfig c;
  c.parts = 2;
  World world(c);
  const double yaw0 = world.robot_pose().yaw;
  world.drive(0.0, 1.0);
  world.step(120);
  EXPECT_GT(std::remainder(world.robot_pose().yaw - yaw0, 2 * kPi), 0.3);
}

TEST(World, StorageLayoutKeepsCubesApartInsideWallsAndRaysClear) {
  for (int n : {2, 6, 19}) {
    WorldConfig c;
    c.parts = n;
    c.seed = 7;
    World world(c);
    for (int i = 0; i < n; ++i) {
      const Vec2 p = world.storage_position(i);
      EXPECT_LT(std::abs(p.x), c.workspace / 2 - 0.5);
      EXPECT_LT(std::abs(p.y), c.workspace / 2 - 0.5);
      const Point3 cube = world.cube_position(i);
      EXPECT_NEAR(cube.x, p.x, 1e-6);
      EXPECT_NEAR(cube.z, kCubeEdge / 2, 1e-3);
      for (int j = 0; j < n; ++j) {
        if (i == j) continue;
        const Vec2 q = world.storage_position(j);
        EXPECT_GT(std::hypot(p.x - q.x, p.y - q.y), 0.5) << n << " parts: " << i << " vs " << j;
        // Cube j is not within 0.3 m of the ray from the centre to cube i.
        const double len = std::hypot(p.x, p.y);
        const double along = (q.x * p.x + q.y * p.y) / len;
        const double across = std::abs(q.x * p.y - q.y * p.x) / len;
        if (along > 0 && along < len) {
          EXPECT_GT(across, 0.3) << n << " parts: " << j << " blocks the ray to " << i;
        }
      }
    }
  }
}

TEST(World, SeedChangesLayoutAndSameSeedRepeatsIt) {
  WorldConfig c;
  c.parts = 5;
  c.seed = 1;
  World a(c), b(c);
  c.seed = 2;
  World d(c);
  EXPECT_EQ(a.storage_position(3).x, b.storage_position(3).x);
  EXPECT_NE(a.storage_position(3).x, d.storage_position(3).x);
}

// The robot starts at the assembly centre facing +x; goals all around it, 1.2 m away.
TEST(Controller, ReachesGoalsInAllDirections) {
  for (int k = 0; k < 8; ++k) {
    WorldConfig c;
    c.parts = 1;
    World world(c);
    ControllerConfig cc;
    Controller control(world, cc);
    const double a = k * kPi / 4;
    const Vec2 goal{1.2 * std::cos(a), 1.2 * std::sin(a)};
    const MotionResult r = control.drive_to(goal);
    ASSERT_TRUE(r.ok) << "direction " << k << ": " << r.reason;
    const Pose2 p = world.robot_pose();
    EXPECT_LT(std::hypot(p.x - goal.x, p.y - goal.y), cc.goal_tolerance + 0.01)
        << "direction " << k;
    EXPECT_LT(r.duration, 20.0);
    EXPECT_GT(r.path_length, 1.1);
  }
}

TEST(Controller, FacesAPoint) {
  WorldConfig c;
  c.parts = 1;
  World world(c);
  ControllerConfig cc;
  Controller control(world, cc);
  const MotionResult r = control.face({-1.0, -1.0});
  ASSERT_TRUE(r.ok) << r.reason;
  const Pose2 p = world.robot_pose();
  const double err = std::remainder(std::atan2(-1.0 - p.y, -1.0 - p.x) - p.yaw, 2 * kPi);
  EXPECT_LT(std::abs(err), 2 * cc.heading_tolerance);
}

TEST(Controller, BacksOffWhenDrivingIntoAWallAndGivesUpAtTheTimeLimit) {
  WorldConfig c;
  c.parts = 1;
  World world(c);
  ControllerConfig cc;
  cc.time_limit = 30;
  Controller control(world, cc);
  // A goal beyond the east wall cannot be reached.
  const MotionResult r = control.drive_to({c.workspace / 2 + 1.0, 0.0});
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.reason, "time limit");
  EXPECT_GE(r.backoffs, 1);
  EXPECT_LT(world.robot_pose().x, c.workspace / 2);
}

// Drives to the cube of part 0, grasps it and carries it; it must keep its place relative
// to the gripper. Then releases at the slot, fixed to part 1 which is placed first.
TEST(Gripper, GraspedCubeFollowsAndReleaseLeavesItFixed) {
  WorldConfig c;
  c.parts = 2;
  World world(c);
  Controller control(world, ControllerConfig{});
  auto fetch = [&](int part) {
    const Point3 cube = world.cube_position(part);
    const double len = std::hypot(cube.x, cube.y);
    const Vec2 ray{cube.x / len, cube.y / len};
    const double stand = World::gripper_offset() + 0.015;
    ASSERT_TRUE(control
                    .follow(control.plan_path({world.robot_pose().x, world.robot_pose().y},
                                              {cube.x - ray.x * stand, cube.y - ray.y * stand}))
                    .ok);
    ASSERT_TRUE(control.face({cube.x, cube.y}).ok);
    EXPECT_FALSE(world.grasp(1 - part)) << "the other cube is far away";
    ASSERT_TRUE(world.grasp(part));
    EXPECT_EQ(world.held(), part);
  };
  auto offset_to_gripper = [&](int part) {
    const Point3 q = world.cube_position(part);
    const Pose2 p = world.robot_pose();
    // cube position in the robot frame
    const double dx = q.x - p.x, dy = q.y - p.y;
    return Vec2{dx * std::cos(p.yaw) + dy * std::sin(p.yaw),
                -dx * std::sin(p.yaw) + dy * std::cos(p.yaw)};
  };
  std::vector<int> fixed;
  auto place = [&](int part, std::vector<int> attach) {
    const Vec2 slot = world.slot_position(part);
    const double len = std::hypot(slot.x, slot.y);
    const Vec2 drop{slot.x + slot.x / len * World::gripper_offset(),
                    slot.y + slot.y / len * World::gripper_offset()};
    const Vec2 before = offset_to_gripper(part);
    ASSERT_TRUE(
        control.follow(control.plan_path({world.robot_pose().x, world.robot_pose().y}, drop)).ok);
    ASSERT_TRUE(control.face(slot).ok);
    const Vec2 after = offset_to_gripper(part);
    // Carried metres without moving in the gripper by more than a few millimetres.
    EXPECT_NEAR(after.x, before.x, 0.005);
    EXPECT_NEAR(after.y, before.y, 0.005);
    EXPECT_GT(world.cube_position(part).z, 0.03);
    fixed = world.release(attach);
  };

  fetch(1);
  place(1, {0});  // part 0 not placed yet: nothing to fix to
  EXPECT_TRUE(fixed.empty());
  EXPECT_TRUE(world.is_placed(1));
  EXPECT_EQ(world.held(), -1);
  ASSERT_TRUE(control.reverse(0.25).ok);
  fetch(0);
  const Point3 start0 = world.cube_position(0);
  place(0, {1});
  EXPECT_EQ(fixed, std::vector<int>{1});
  EXPECT_TRUE(world.is_fixed_to(0, 1));
  const Vec2 slot0 = world.slot_position(0);
  const Point3 at = world.cube_position(0);
  EXPECT_LT(std::hypot(at.x - slot0.x, at.y - slot0.y), 0.06);
  EXPECT_GT(std::hypot(at.x - start0.x, at.y - start0.y), 1.0);
  // Drive away; the placed cubes stay where they are, on the floor.
  ASSERT_TRUE(control.reverse(0.3).ok);
  ASSERT_TRUE(control.drive_to({2.0, -2.0}).ok);
  world.step(240);
  for (int part : {0, 1}) {
    const Point3 now = world.cube_position(part);
    const Vec2 slot = world.slot_position(part);
    EXPECT_LT(std::hypot(now.x - slot.x, now.y - slot.y), 0.06) << part;
    EXPECT_NEAR(now.z, kCubeEdge / 2, 0.005) << part;
  }
  EXPECT_NEAR(world.cube_position(0).x, at.x, 0.002);
  EXPECT_FALSE(world.grasp(0)) << "a placed cube cannot be picked again";
}

}  // namespace
}  // namespace rar::sim
