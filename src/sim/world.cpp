// The Bullet world: floor, walls, cubes, the Jetbot and its gripper. The only file that
// includes Bullet, so the rest of the stage compiles fast.
#include <btBulletDynamicsCommon.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <stdexcept>

#include "rar/sim.hpp"

namespace rar::sim {

WheelSpeeds wheel_speeds(double v, double omega, double r, double wheel_base) {
  return {(2 * v - omega * wheel_base) / (2 * r), (2 * v + omega * wheel_base) / (2 * r)};
}

namespace {

// Collision groups: the held cube is lifted off the floor (no floor contact, no gravity:
// the gripper carries it) but still hits walls and other cubes.
enum Group : int { kFloor = 1, kWall = 2, kRobot = 4, kCube = 8, kHeld = 16 };

// Chassis frame: the origin is the centre of mass, x forward, z up. The driven axle is
// ahead of the centre of mass and the caster behind it, so the robot rests on a tripod.
constexpr double kChassisHalfX = 0.07, kChassisHalfY = 0.04, kChassisHalfZ = 0.02;
constexpr double kChassisHeight = 0.05;  // centre of mass above the floor
constexpr double kAxleX = 0.025;         // axle ahead of the centre of mass
constexpr double kAxleZ = kWheelRadius - kChassisHeight;
constexpr double kWheelHalfWidth = 0.01;
constexpr double kCasterRadius = 0.015;
constexpr double kCasterX = -0.045;
constexpr double kChassisMass = 0.8, kWheelMass = 0.05, kCubeMass = 0.1;
// Held cube centre ahead of the axle: chassis front + half a cube + 1 cm gap.
constexpr double kGripperOffset = (kChassisHalfX - kAxleX) + kCubeEdge / 2 + 0.01;
constexpr double kReach = 0.045;  // cube centre within this of the gripper point

constexpr double kPi = 3.14159265358979323846;

// A uniform double in [0, 1) from mt19937's standardized output, so layouts do not depend
// on the standard library's distribution implementation.
double unit(std::mt19937& gen) { return gen() / 4294967296.0; }

}  // namespace

struct World::Impl {
  WorldConfig cfg;
  // Declaration order is destruction order in reverse: the dynamics world goes first.
  btDefaultCollisionConfiguration collision_config;
  btCollisionDispatcher dispatcher{&collision_config};
  btDbvtBroadphase broadphase;
  btSequentialImpulseConstraintSolver solver;
  btDiscreteDynamicsWorld dynamics{&dispatcher, &broadphase, &solver, &collision_config};

  std::vector<std::unique_ptr<btCollisionShape>> shapes;
  std::vector<std::unique_ptr<btMotionState>> motion_states;
  std::vector<std::unique_ptr<btRigidBody>> bodies;
  std::vector<std::unique_ptr<btTypedConstraint>> constraints;

  btRigidBody* chassis = nullptr;
  btRigidBody* wheel_left = nullptr;
  btRigidBody* wheel_right = nullptr;
  btHingeConstraint* hinge_left = nullptr;
  btHingeConstraint* hinge_right = nullptr;
  std::vector<btRigidBody*> cubes;
  std::vector<Vec2> storage, slots;
  std::vector<double> cube_angles;
  std::vector<bool> placed;
  std::map<std::pair<int, int>, btTypedConstraint*> cube_links;
  btTypedConstraint* grip = nullptr;
  int held = -1;
  long steps = 0;
  WheelSpeeds targets;

  explicit Impl(const WorldConfig& c) : cfg(c) {
    dynamics.setGravity(btVector3(0, 0, -9.81));
    build_room();
    build_layout();
    build_cubes();
    build_robot();
  }

  ~Impl() {
    // Constraints reference bodies: remove them first, then the bodies.
    for (auto& c : constraints) dynamics.removeConstraint(c.get());
    for (auto& b : bodies) dynamics.removeRigidBody(b.get());
  }

  btCollisionShape* keep(btCollisionShape* s) {
    shapes.emplace_back(s);
    return s;
  }

  btRigidBody* add_body(btCollisionShape* shape, double mass, const btTransform& pose, int group,
                        int mask, double friction) {
    btVector3 inertia(0, 0, 0);
    if (mass > 0) shape->calculateLocalInertia(mass, inertia);
    auto* ms = new btDefaultMotionState(pose);
    motion_states.emplace_back(ms);
    btRigidBody::btRigidBodyConstructionInfo info(mass, ms, shape, inertia);
    info.m_friction = friction;
    auto* body = new btRigidBody(info);
    bodies.emplace_back(body);
    dynamics.addRigidBody(body, group, mask);
    return body;
  }

  template <class C>
  C* add_constraint(C* c, bool disable_collisions) {
    constraints.emplace_back(c);
    dynamics.addConstraint(c, disable_collisions);
    return c;
  }

  void remove_constraint(btTypedConstraint* c) {
    dynamics.removeConstraint(c);
    auto it = std::find_if(constraints.begin(), constraints.end(),
                           [c](const auto& p) { return p.get() == c; });
    if (it != constraints.end()) constraints.erase(it);
  }

  void build_room() {
    const double half = cfg.workspace / 2;
    btTransform t;
    t.setIdentity();
    t.setOrigin(btVector3(0, 0, -0.05));
    add_body(keep(new btBoxShape(btVector3(half, half, 0.05))), 0, t, kFloor, -1, 1.0);
    const double h = 0.25, th = 0.05;
    for (int side = 0; side < 4; ++side) {
      const bool along_x = side < 2;
      const double s = (side % 2 == 0) ? 1 : -1;
      btVector3 half_ext = along_x ? btVector3(half + th, th, h) : btVector3(th, half + th, h);
      t.setOrigin(along_x ? btVector3(0, s * (half + th), h) : btVector3(s * (half + th), 0, h));
      add_body(keep(new btBoxShape(half_ext)), 0, t, kWall, -1, 0.5);
    }
  }

  // Evenly spaced angles (seeded offset and jitter, seeded assignment to parts) and a seeded
  // radius per cube: neighbours stay at least 70% of the even spacing apart in angle, and
  // the ray from the assembly centre to each cube is free of other cubes.
  void build_layout() {
    const int n = cfg.parts;
    std::mt19937 gen(cfg.seed);
    const double spacing = 2 * kPi / n;
    const double offset = unit(gen) * spacing;
    std::vector<int> perm(n);
    for (int i = 0; i < n; ++i) perm[i] = i;
    for (int i = n - 1; i > 0; --i) std::swap(perm[i], perm[gen() % (i + 1)]);
    cube_angles.assign(n, 0);
    storage.assign(n, {});
    slots.assign(n, {});
    for (int k = 0; k < n; ++k) {
      const double jitter = (unit(gen) - 0.5) * 0.3 * spacing;
      const double angle = std::remainder(offset + k * spacing + jitter, 2 * kPi);
      const double radius =
          cfg.storage_radius_min + unit(gen) * (cfg.storage_radius_max - cfg.storage_radius_min);
      const int part = perm[k];
      cube_angles[part] = angle;
      storage[part] = {cfg.assembly_centre.x + radius * std::cos(angle),
                       cfg.assembly_centre.y + radius * std::sin(angle)};
      slots[part] = {cfg.assembly_centre.x + cfg.slot_radius * std::cos(angle),
                     cfg.assembly_centre.y + cfg.slot_radius * std::sin(angle)};
    }
    placed.assign(n, false);
  }

  void build_cubes() {
    auto* shape = keep(new btBoxShape(btVector3(kCubeEdge / 2, kCubeEdge / 2, kCubeEdge / 2)));
    for (int i = 0; i < cfg.parts; ++i) {
      btTransform t;
      t.setIdentity();
      t.setOrigin(btVector3(storage[i].x, storage[i].y, kCubeEdge / 2));
      t.setRotation(btQuaternion(btVector3(0, 0, 1), cube_angles[i]));
      auto* cube =
          add_body(shape, kCubeMass, t, kCube, kFloor | kWall | kRobot | kCube | kHeld, 0.6);
      cube->setUserIndex(i);
      cubes.push_back(cube);
    }
  }

  void build_robot() {
    auto* compound = new btCompoundShape();
    keep(compound);
    btTransform local;
    local.setIdentity();
    compound->addChildShape(
        local, keep(new btBoxShape(btVector3(kChassisHalfX, kChassisHalfY, kChassisHalfZ))));
    local.setOrigin(btVector3(kCasterX, 0, -kChassisHeight + kCasterRadius));
    compound->addChildShape(local, keep(new btSphereShape(kCasterRadius)));

    const Vec2 c = cfg.assembly_centre;
    btTransform pose;
    pose.setIdentity();
    pose.setOrigin(btVector3(c.x - kAxleX, c.y, kChassisHeight));
    // The caster is frictionless (a passive ball); so is the chassis box, which only touches
    // cubes and walls when something went wrong.
    chassis = add_body(compound, kChassisMass, pose, kRobot, kFloor | kWall | kCube | kHeld, 0.0);
    chassis->setActivationState(DISABLE_DEACTIVATION);

    auto* wheel_shape =
        keep(new btCylinderShape(btVector3(kWheelRadius, kWheelHalfWidth, kWheelRadius)));
    auto make_wheel = [&](double side, btHingeConstraint*& hinge) {
      const btVector3 pivot(kAxleX, side * kWheelBase / 2, kAxleZ);
      btTransform wp;
      wp.setIdentity();
      wp.setOrigin(pose(pivot));
      auto* wheel = add_body(wheel_shape, kWheelMass, wp, kRobot, kFloor | kWall | kCube, 1.2);
      wheel->setActivationState(DISABLE_DEACTIVATION);
      wheel->setRollingFriction(0.0);
      hinge = add_constraint(new btHingeConstraint(*chassis, *wheel, pivot, btVector3(0, 0, 0),
                                                   btVector3(0, 1, 0), btVector3(0, 1, 0)),
                             true);
      return wheel;
    };
    wheel_left = make_wheel(+1, hinge_left);
    wheel_right = make_wheel(-1, hinge_right);
    set_wheels({0, 0});
  }

  void set_wheels(WheelSpeeds w) {
    targets = w;
    const double impulse = cfg.wheel_torque * cfg.time_step;
    // Bullet's hinge motor velocity is that of A (chassis) relative to B (wheel) about the
    // axis; the wheel rolls forward (+x) when it spins about +y relative to the chassis,
    // hence the sign.
    hinge_left->enableAngularMotor(true, -w.left, impulse);
    hinge_right->enableAngularMotor(true, -w.right, impulse);
  }

  double wheel_rate(const btRigidBody* wheel) const {
    const btVector3 axle = chassis->getWorldTransform().getBasis() * btVector3(0, 1, 0);
    return (wheel->getAngularVelocity() - chassis->getAngularVelocity()).dot(axle);
  }

  Pose2 pose() const {
    const btTransform& t = chassis->getWorldTransform();
    const btVector3 axle = t(btVector3(kAxleX, 0, 0));
    const btVector3 fwd = t.getBasis() * btVector3(1, 0, 0);
    return {axle.x(), axle.y(), std::atan2(fwd.y(), fwd.x())};
  }

  Vec2 gripper() const {
    const Pose2 p = pose();
    return {p.x + kGripperOffset * std::cos(p.yaw), p.y + kGripperOffset * std::sin(p.yaw)};
  }

  void set_group(btRigidBody* body, int group, int mask) {
    dynamics.removeRigidBody(body);
    dynamics.addRigidBody(body, group, mask);
  }

  void check(int part) const {
    if (part < 0 || part >= cfg.parts)
      throw std::out_of_range("sim: part " + std::to_string(part) + " outside 0.." +
                              std::to_string(cfg.parts - 1));
  }
};

World::World(const WorldConfig& config) {
  if (config.parts < 1) throw std::invalid_argument("sim: a world needs at least one part");
  if (!(config.time_step > 0)) throw std::invalid_argument("sim: time_step must be > 0");
  impl_ = std::make_unique<Impl>(config);
}

World::~World() = default;

const WorldConfig& World::config() const { return impl_->cfg; }
int World::parts() const { return impl_->cfg.parts; }

void World::step(int n) {
  for (int i = 0; i < n; ++i) {
    // maxSubSteps = 0: exactly one step of time_step, no interpolation.
    impl_->dynamics.stepSimulation(impl_->cfg.time_step, 0);
    ++impl_->steps;
  }
}

double World::time() const { return impl_->steps * impl_->cfg.time_step; }
long World::steps() const { return impl_->steps; }

WheelSpeeds World::drive(double v, double omega) {
  const auto& c = impl_->cfg;
  v = std::clamp(v, -c.max_speed, c.max_speed);
  omega = std::clamp(omega, -c.max_turn_rate, c.max_turn_rate);
  const WheelSpeeds w = wheel_speeds(v, omega);
  impl_->set_wheels(w);
  return w;
}

WheelSpeeds World::wheel_targets() const { return impl_->targets; }
WheelSpeeds World::wheel_rates() const {
  return {impl_->wheel_rate(impl_->wheel_left), impl_->wheel_rate(impl_->wheel_right)};
}

Pose2 World::robot_pose() const { return impl_->pose(); }
Vec2 World::gripper_point() const { return impl_->gripper(); }
double World::gripper_offset() { return kGripperOffset; }

Point3 World::cube_position(int part) const {
  impl_->check(part);
  const btVector3 o = impl_->cubes[part]->getWorldTransform().getOrigin();
  return {o.x(), o.y(), o.z()};
}

double World::cube_yaw(int part) const {
  impl_->check(part);
  const btVector3 fwd = impl_->cubes[part]->getWorldTransform().getBasis() * btVector3(1, 0, 0);
  return std::atan2(fwd.y(), fwd.x());
}

Vec2 World::storage_position(int part) const {
  impl_->check(part);
  return impl_->storage[part];
}

Vec2 World::slot_position(int part) const {
  impl_->check(part);
  return impl_->slots[part];
}

bool World::in_reach(int part) const {
  impl_->check(part);
  const Point3 c = cube_position(part);
  const Vec2 g = gripper_point();
  return std::hypot(c.x - g.x, c.y - g.y) <= kReach && c.z < kCubeEdge;
}

bool World::grasp(int part) {
  impl_->check(part);
  auto& m = *impl_;
  if (m.held >= 0 || m.placed[part] || !in_reach(part)) return false;
  btRigidBody* cube = m.cubes[part];
  // Lifted: no floor contact and no gravity while held; nothing else about it changes.
  m.set_group(cube, kHeld, kWall | kCube);
  cube->setFlags(cube->getFlags() | BT_DISABLE_WORLD_GRAVITY);
  cube->setGravity(btVector3(0, 0, 0));
  cube->setActivationState(DISABLE_DEACTIVATION);
  const btTransform rel = m.chassis->getWorldTransform().inverse() * cube->getWorldTransform();
  btTransform identity;
  identity.setIdentity();
  m.grip = m.add_constraint(new btFixedConstraint(*m.chassis, *cube, rel, identity), true);
  m.held = part;
  return true;
}

int World::held() const { return impl_->held; }

std::vector<int> World::release(const std::vector<int>& attach_to) {
  auto& m = *impl_;
  if (m.held < 0) return {};
  const int part = m.held;
  btRigidBody* cube = m.cubes[part];
  m.remove_constraint(m.grip);
  m.grip = nullptr;
  m.held = -1;
  cube->setFlags(cube->getFlags() & ~BT_DISABLE_WORLD_GRAVITY);
  m.set_group(cube, kCube, kFloor | kWall | kRobot | kCube | kHeld);  // gravity restored here
  cube->setLinearVelocity(btVector3(0, 0, 0));
  cube->setAngularVelocity(btVector3(0, 0, 0));
  cube->forceActivationState(ACTIVE_TAG);
  m.placed[part] = true;
  std::vector<int> fixed;
  for (int other : attach_to) {
    if (other < 0 || other >= m.cfg.parts || other == part || !m.placed[other]) continue;
    const auto key = std::minmax(part, other);
    if (m.cube_links.count(key)) continue;
    btRigidBody* b = m.cubes[other];
    const btTransform rel = b->getWorldTransform().inverse() * cube->getWorldTransform();
    btTransform identity;
    identity.setIdentity();
    m.cube_links[key] = m.add_constraint(new btFixedConstraint(*b, *cube, rel, identity), true);
    fixed.push_back(other);
  }
  return fixed;
}

bool World::is_placed(int part) const {
  impl_->check(part);
  return impl_->placed[part];
}

bool World::is_fixed_to(int a, int b) const {
  return impl_->cube_links.count(std::minmax(a, b)) > 0;
}

}  // namespace rar::sim

namespace rar::sim {

std::vector<World::BoxView> World::boxes() const {
  const auto& m = *impl_;
  std::vector<BoxView> out;
  auto add = [&](const btTransform& t, BoxView::Kind kind, int part, Point3 half) {
    BoxView b;
    b.kind = kind;
    b.part = part;
    btScalar gl[16];
    t.getOpenGLMatrix(gl);
    for (int i = 0; i < 16; ++i) b.transform[i] = static_cast<float>(gl[i]);
    b.half_extents = half;
    out.push_back(b);
  };
  const double c = kCubeEdge / 2;
  for (int i = 0; i < m.cfg.parts; ++i)
    add(m.cubes[i]->getWorldTransform(), BoxView::kCube, i, {c, c, c});
  const btTransform& t = m.chassis->getWorldTransform();
  add(t, BoxView::kChassis, -1, {kChassisHalfX, kChassisHalfY, kChassisHalfZ});
  btTransform caster;
  caster.setIdentity();
  caster.setOrigin(btVector3(kCasterX, 0, -kChassisHeight + kCasterRadius));
  add(t * caster, BoxView::kCaster, -1, {kCasterRadius, kCasterRadius, kCasterRadius});
  for (const btRigidBody* w : {m.wheel_left, m.wheel_right})
    add(w->getWorldTransform(), BoxView::kWheel, -1, {kWheelRadius, kWheelHalfWidth, kWheelRadius});
  return out;
}

}  // namespace rar::sim
