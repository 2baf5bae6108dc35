#include "services/simulator/object_catalog.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>

namespace clasp::sim {
namespace {

constexpr double kPi = std::numbers::pi;

Eigen::Isometry3d At(double x, double y, double z) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(x, y, z);
  return X;
}

Eigen::Isometry3d AtRotated(double x, double y, double z, const Eigen::Matrix3d& R) {
  Eigen::Isometry3d X = At(x, y, z);
  X.linear() = R;
  return X;
}

// Rotation taking +z to the horizontal direction at angle `heading` from +x.
Eigen::Matrix3d AxisHorizontal(double heading_rad) {
  return (Eigen::AngleAxisd(heading_rad, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitY()))
      .toRotationMatrix();
}

PartSpec Box(std::string name, Eigen::Vector3d size, Eigen::Isometry3d X, double mass,
             cv::Vec3b rgb) {
  PartSpec p;
  p.name = std::move(name);
  p.kind = GeomKind::kBox;
  p.box_size_m = size;
  p.X_OP = X;
  p.mass_kg = mass;
  p.rgb = rgb;
  return p;
}

PartSpec Sphere(std::string name, double r, Eigen::Isometry3d X, double mass, cv::Vec3b rgb) {
  PartSpec p;
  p.name = std::move(name);
  p.kind = GeomKind::kSphere;
  p.radius_m = r;
  p.X_OP = X;
  p.mass_kg = mass;
  p.rgb = rgb;
  return p;
}

PartSpec Round(std::string name, GeomKind kind, double r, double length, Eigen::Isometry3d X,
               double mass, cv::Vec3b rgb) {
  PartSpec p;
  p.name = std::move(name);
  p.kind = kind;
  p.radius_m = r;
  p.length_m = length;
  p.X_OP = X;
  p.mass_kg = mass;
  p.rgb = rgb;
  return p;
}

// A prism extruded along y (from -length/2 to +length/2) over a convex polygon in the xz
// plane given counter-clockwise seen from +y... i.e. ordered so that x->z turns positively.
PartSpec Prism(std::string name, const std::vector<Eigen::Vector2d>& section_xz, double length,
               Eigen::Isometry3d X, double mass, cv::Vec3b rgb) {
  PartSpec p;
  p.name = std::move(name);
  p.kind = GeomKind::kConvex;
  const int n = static_cast<int>(section_xz.size());
  for (const auto& v : section_xz) p.vertices_m.emplace_back(v.x(), -length / 2, v.y());
  for (const auto& v : section_xz) p.vertices_m.emplace_back(v.x(), length / 2, v.y());
  // The section is ordered counter-clockwise in (x, z), which seen from -y (outside the
  // y = -L/2 cap) is counter-clockwise: the -y cap uses it as is.
  std::vector<int> cap_neg, cap_pos;
  for (int i = 0; i < n; ++i) cap_neg.push_back(i);
  for (int i = n - 1; i >= 0; --i) cap_pos.push_back(n + i);
  p.faces.push_back(cap_neg);
  p.faces.push_back(cap_pos);
  for (int i = 0; i < n; ++i) {
    const int j = (i + 1) % n;
    p.faces.push_back({i, n + i, n + j, j});
  }
  // Put the part origin at the vertex centroid, strictly inside the hull (ODE's convex
  // collider expects an interior origin).
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& v : p.vertices_m) centroid += v;
  centroid /= static_cast<double>(p.vertices_m.size());
  for (auto& v : p.vertices_m) v -= centroid;
  p.X_OP = X;
  p.X_OP.translation() += X.linear() * centroid;
  p.mass_kg = mass;
  p.rgb = rgb;
  return p;
}

void Finish(ObjectModel& m) {
  // Recentre O on the footprint's bounding box and put the lowest point at z = 0.
  double min_x = std::numeric_limits<double>::infinity(), max_x = -min_x;
  double min_y = min_x, max_y = -min_x, min_z = min_x, max_z = -min_x;
  for (const PartSpec& part : m.parts) {
    for (const Eigen::Vector3d& p : PartOutlinePoints(part, part.X_OP)) {
      min_x = std::min(min_x, p.x());
      max_x = std::max(max_x, p.x());
      min_y = std::min(min_y, p.y());
      max_y = std::max(max_y, p.y());
      min_z = std::min(min_z, p.z());
      max_z = std::max(max_z, p.z());
    }
  }
  const Eigen::Vector3d shift(-(min_x + max_x) / 2, -(min_y + max_y) / 2, -min_z);
  m.mass_kg = 0.0;
  m.p_OCm.setZero();
  for (PartSpec& part : m.parts) {
    part.X_OP.translation() += shift;
    m.mass_kg += part.mass_kg;
    m.p_OCm += part.mass_kg * part.X_OP.translation();
  }
  m.p_OCm /= m.mass_kg;
  m.grasp.p_OF += shift;
  m.footprint_half_extents_m = Eigen::Vector2d((max_x - min_x) / 2, (max_y - min_y) / 2);
  m.height_m = max_z - min_z;
}

ObjectModel MakeModel(ObjectClass c) {
  ObjectModel m;
  m.object_class = c;
  switch (c) {
    case ObjectClass::kBanana: {
      // Curved: four capsules along an arc of radius 0.12 m spanning 80 degrees.
      const cv::Vec3b yellow{240, 210, 40};
      constexpr double kR = 0.12, kRadius = 0.016;
      std::vector<Eigen::Vector2d> nodes;
      for (int i = 0; i <= 4; ++i) {
        const double t = (-40.0 + 20.0 * i) * kPi / 180;
        nodes.emplace_back(kR * std::sin(t), kR * std::cos(t) - kR);
      }
      for (int i = 0; i < 4; ++i) {
        const Eigen::Vector2d a = nodes[i], b = nodes[i + 1];
        const Eigen::Vector2d mid = (a + b) / 2;
        const double heading = std::atan2(b.y() - a.y(), b.x() - a.x());
        m.parts.push_back(Round("segment", GeomKind::kCapsule, kRadius, (b - a).norm(),
                                AtRotated(mid.x(), mid.y(), kRadius, AxisHorizontal(heading)), 0.03,
                                i == 0 ? cv::Vec3b{120, 140, 40} : yellow));
      }
      m.grasp = {Eigen::Vector3d(0, 0, 0.006), 0.0, 2 * kRadius};
      break;
    }
    case ObjectClass::kDuck: {
      // A toy duck 6.3 cm tall: flat base, body, head and beak.
      const cv::Vec3b yellow{255, 200, 0};
      m.parts.push_back(Box("base", {0.04, 0.03, 0.006}, At(0, 0, 0.003), 0.006, yellow));
      m.parts.push_back(Sphere("body", 0.022, At(0, 0, 0.024), 0.03, yellow));
      m.parts.push_back(Sphere("head", 0.013, At(0.014, 0, 0.050), 0.008, yellow));
      m.parts.push_back(
          Box("beak", {0.014, 0.01, 0.005}, At(0.031, 0, 0.049), 0.001, cv::Vec3b{255, 110, 0}));
      m.grasp = {Eigen::Vector3d(0.002, 0, 0.014), 0.0, 0.044};
      break;
    }
    case ObjectClass::kLego: {
      const cv::Vec3b red{210, 20, 30};
      m.parts.push_back(Box("brick", {0.064, 0.032, 0.0192}, At(0, 0, 0.0096), 0.026, red));
      for (double x : {-0.024, -0.008, 0.008, 0.024}) {
        for (double y : {-0.008, 0.008}) {
          m.parts.push_back(Round("stud", GeomKind::kCylinder, 0.0048, 0.0045,
                                  At(x, y, 0.0192 + 0.00225), 0.0005, red));
        }
      }
      m.grasp = {Eigen::Vector3d(0, 0, 0.003), 0.0, 0.032};
      break;
    }
    case ObjectClass::kPear: {
      // A toy pear 7 cm tall with a flattened bottom.
      const cv::Vec3b green{170, 200, 60};
      m.parts.push_back(
          Round("bottom", GeomKind::kCylinder, 0.015, 0.008, At(0, 0, 0.004), 0.01, green));
      m.parts.push_back(Sphere("lower", 0.025, At(0, 0, 0.027), 0.1, green));
      m.parts.push_back(Sphere("upper", 0.016, At(0, 0, 0.050), 0.03, green));
      m.parts.push_back(Round("stem", GeomKind::kCylinder, 0.0025, 0.004, At(0, 0, 0.067), 0.001,
                              cv::Vec3b{110, 70, 30}));
      m.grasp = {Eigen::Vector3d(0, 0, 0.020), 0.0, 0.05};
      break;
    }
    case ObjectClass::kTeddy: {
      // A sitting teddy 6.4 cm tall: body on the table with two legs, head, ears, arms.
      const cv::Vec3b brown{150, 95, 55};
      m.parts.push_back(Sphere("body", 0.022, At(0, 0, 0.022), 0.04, brown));
      m.parts.push_back(Sphere("head", 0.015, At(-0.003, 0, 0.049), 0.02, brown));
      for (double y : {-0.011, 0.011}) {
        m.parts.push_back(Sphere("ear", 0.005, At(-0.004, y, 0.059), 0.001, brown));
        m.parts.push_back(Sphere("leg", 0.010, At(0.018, y * 1.1, 0.010), 0.006, brown));
        m.parts.push_back(Sphere("arm", 0.008, At(0.006, y * 2.2, 0.030), 0.003, brown));
      }
      m.parts.push_back(
          Sphere("muzzle", 0.006, At(0.011, 0, 0.046), 0.001, cv::Vec3b{220, 190, 150}));
      // Jaws close front-to-back (along O's x) across the body.
      m.grasp = {Eigen::Vector3d(0, 0, 0.014), kPi / 2, 0.044};
      break;
    }
    case ObjectClass::kCuboid: {
      m.parts.push_back(
          Box("block", {0.04, 0.04, 0.05}, At(0, 0, 0.025), 0.06, cv::Vec3b{30, 90, 220}));
      m.grasp = {Eigen::Vector3d(0, 0, 0.012), 0.0, 0.04};
      break;
    }
    case ObjectClass::kCylinder: {
      m.parts.push_back(Round("block", GeomKind::kCylinder, 0.02, 0.06, At(0, 0, 0.03), 0.05,
                              cv::Vec3b{250, 130, 20}));
      m.grasp = {Eigen::Vector3d(0, 0, 0.015), 0.0, 0.04};
      break;
    }
    case ObjectClass::kSemiCylinder: {
      std::vector<Eigen::Vector2d> section;
      constexpr int kSegments = 12;
      for (int i = 0; i <= kSegments; ++i) {
        const double t = kPi * i / kSegments;
        section.emplace_back(0.025 * std::cos(t), 0.025 * std::sin(t));
      }
      // Counter-clockwise in (x, z) runs from +x over the top to -x, then the flat base.
      m.parts.push_back(Prism("block", section, 0.05, At(0, 0, 0), 0.04, cv::Vec3b{140, 60, 200}));
      m.grasp = {Eigen::Vector3d(0, 0, 0.003), 0.0, 0.05};
      break;
    }
    case ObjectClass::kBall: {
      m.parts.push_back(Sphere("ball", 0.025, At(0, 0, 0.025), 0.05, cv::Vec3b{230, 60, 150}));
      m.grasp = {Eigen::Vector3d(0, 0, 0.012), 0.0, 0.05};
      break;
    }
    case ObjectClass::kTriangular: {
      const double h = 0.045 * std::sqrt(3.0) / 2;
      m.parts.push_back(Prism("block", {{0.0225, 0}, {0, h}, {-0.0225, 0}}, 0.05, At(0, 0, 0), 0.04,
                              cv::Vec3b{40, 180, 90}));
      m.grasp = {Eigen::Vector3d(0, 0, 0.003), 0.0, 0.05};
      break;
    }
    case ObjectClass::kHammer: {
      m.parts.push_back(
          Box("handle", {0.20, 0.024, 0.022}, At(0, 0, 0.011), 0.06, cv::Vec3b{190, 140, 80}));
      m.parts.push_back(
          Box("head", {0.026, 0.10, 0.026}, At(0.113, 0, 0.013), 0.30, cv::Vec3b{90, 90, 100}));
      // Handle just below the head, near the centre of mass.
      m.grasp = {Eigen::Vector3d(0.085, 0, 0.004), 0.0, 0.024};
      break;
    }
    case ObjectClass::kScissors: {
      const cv::Vec3b blade{190, 190, 200}, ring{220, 40, 40};
      m.parts.push_back(Box("blades", {0.10, 0.018, 0.008}, At(0.05, 0, 0.004), 0.03, blade));
      m.parts.push_back(Box("pivot", {0.014, 0.02, 0.010}, At(0.0, 0, 0.005), 0.004, blade));
      for (double y : {-0.018, 0.018}) {
        // Each finger ring as a square loop of four bars.
        m.parts.push_back(
            Box("ring", {0.036, 0.006, 0.008}, At(-0.03, y + 0.012, 0.004), 0.004, ring));
        m.parts.push_back(
            Box("ring", {0.036, 0.006, 0.008}, At(-0.03, y - 0.012, 0.004), 0.004, ring));
        m.parts.push_back(Box("ring", {0.006, 0.03, 0.008}, At(-0.009, y, 0.004), 0.003, ring));
        m.parts.push_back(Box("ring", {0.006, 0.03, 0.008}, At(-0.051, y, 0.004), 0.003, ring));
      }
      m.grasp = {Eigen::Vector3d(0.02, 0, 0.002), 0.0, 0.016};
      break;
    }
    case ObjectClass::kScrewdriver: {
      m.parts.push_back(Round("handle", GeomKind::kCylinder, 0.013, 0.10,
                              AtRotated(0, 0, 0.013, AxisHorizontal(0)), 0.05,
                              cv::Vec3b{240, 220, 30}));
      m.parts.push_back(Round("shaft", GeomKind::kCylinder, 0.0035, 0.10,
                              AtRotated(0.10, 0, 0.013, AxisHorizontal(0)), 0.03,
                              cv::Vec3b{160, 160, 170}));
      m.grasp = {Eigen::Vector3d(0.0, 0, 0.005), 0.0, 0.026};
      break;
    }
    case ObjectClass::kSpatula: {
      const cv::Vec3b black{40, 40, 40};
      m.parts.push_back(Box("handle", {0.13, 0.022, 0.016}, At(0, 0, 0.008), 0.04, black));
      m.parts.push_back(Box("neck", {0.03, 0.012, 0.006}, At(0.08, 0, 0.003), 0.006, black));
      m.parts.push_back(
          Box("blade", {0.09, 0.07, 0.003}, At(0.14, 0, 0.0015), 0.03, cv::Vec3b{60, 160, 200}));
      m.grasp = {Eigen::Vector3d(0.02, 0, 0.004), 0.0, 0.022};
      break;
    }
    case ObjectClass::kPliers: {
      const cv::Vec3b grip{30, 60, 200}, steel{150, 150, 160};
      for (double s : {-1.0, 1.0}) {
        const double a = s * 8 * kPi / 180;
        Eigen::Isometry3d X = AtRotated(-0.06, s * 0.012, 0.006,
                                        Eigen::AngleAxisd(-a, Eigen::Vector3d::UnitZ()).matrix());
        m.parts.push_back(Box("handle", {0.10, 0.012, 0.012}, X, 0.04, grip));
      }
      m.parts.push_back(Box("pivot", {0.024, 0.026, 0.014}, At(0.0, 0, 0.007), 0.03, steel));
      m.parts.push_back(Box("jaws", {0.05, 0.02, 0.012}, At(0.035, 0, 0.006), 0.04, steel));
      m.grasp = {Eigen::Vector3d(0.0, 0, 0.003), 0.0, 0.026};
      break;
    }
    case ObjectClass::kUnknown:
      break;
  }
  Finish(m);
  return m;
}

}  // namespace

std::vector<Eigen::Vector3d> PartOutlinePoints(const PartSpec& part,
                                               const Eigen::Isometry3d& X_OP) {
  std::vector<Eigen::Vector3d> out;
  constexpr int kCircle = 24;
  auto ring = [&](const Eigen::Vector3d& c_P, double r) {
    // A horizontal ring in O of radius r around the point; with both circle planes
    // considered the projection of round shapes is covered.
    const Eigen::Vector3d c = X_OP * c_P;
    for (int i = 0; i < kCircle; ++i) {
      const double t = 2 * kPi * i / kCircle;
      out.emplace_back(c + r * Eigen::Vector3d(std::cos(t), std::sin(t), 0));
      out.emplace_back(c + r * Eigen::Vector3d(0, 0, i % 2 ? 1 : -1));
    }
  };
  switch (part.kind) {
    case GeomKind::kBox:
      for (int i = 0; i < 8; ++i) {
        const Eigen::Vector3d s((i & 1) ? 0.5 : -0.5, (i & 2) ? 0.5 : -0.5, (i & 4) ? 0.5 : -0.5);
        out.push_back(X_OP * Eigen::Vector3d(s.cwiseProduct(part.box_size_m)));
      }
      break;
    case GeomKind::kSphere:
      ring(Eigen::Vector3d::Zero(), part.radius_m);
      break;
    case GeomKind::kCapsule:
      ring(Eigen::Vector3d(0, 0, part.length_m / 2), part.radius_m);
      ring(Eigen::Vector3d(0, 0, -part.length_m / 2), part.radius_m);
      break;
    case GeomKind::kCylinder:
      // Points on the two end circles (in the part's own xy plane).
      for (double z : {-part.length_m / 2, part.length_m / 2}) {
        for (int i = 0; i < kCircle; ++i) {
          const double t = 2 * kPi * i / kCircle;
          out.push_back(
              X_OP * Eigen::Vector3d(part.radius_m * std::cos(t), part.radius_m * std::sin(t), z));
        }
      }
      break;
    case GeomKind::kConvex:
      for (const Eigen::Vector3d& v : part.vertices_m) out.push_back(X_OP * v);
      break;
  }
  return out;
}

const ObjectModel& CatalogModel(ObjectClass object_class) {
  static const auto* const kModels = [] {
    auto* models = new std::map<ObjectClass, ObjectModel>();
    for (int i = 1; i <= kNumObjectClasses; ++i) {
      const auto c = static_cast<ObjectClass>(i);
      (*models)[c] = MakeModel(c);
    }
    return models;
  }();
  return kModels->at(object_class);
}

const InstanceColourChoices& InstanceColours(ObjectClass object_class) {
  using V = cv::Vec3b;
  // Toy-block and tool-handle colours: primary plastics.
  const std::vector<V> blocks = {V{210, 40, 40},  V{30, 90, 220},  V{250, 200, 30},
                                 V{40, 170, 80},  V{250, 130, 20}, V{140, 60, 200},
                                 V{230, 60, 150}, V{235, 235, 230}};
  const std::vector<V> handles = {V{210, 40, 40}, V{30, 60, 200}, V{240, 210, 30}, V{40, 40, 40},
                                  V{250, 130, 20}};
  auto with_first = [](V first, std::vector<V> rest) {
    rest.erase(std::remove(rest.begin(), rest.end(), first), rest.end());
    rest.insert(rest.begin(), first);
    return rest;
  };
  static const auto* const kChoices = [&] {
    auto* m = new std::map<ObjectClass, InstanceColourChoices>();
    // Natural colours: ripeness and toy variants.
    (*m)[ObjectClass::kBanana] = {V{240, 210, 40},
                                  {V{240, 210, 40}, V{215, 205, 70}, V{235, 185, 45}}};
    (*m)[ObjectClass::kDuck] = {V{255, 200, 0},
                                {V{255, 200, 0}, V{250, 225, 60}, V{240, 240, 230}}};
    (*m)[ObjectClass::kPear] = {
        V{170, 200, 60}, {V{170, 200, 60}, V{205, 205, 70}, V{120, 150, 50}, V{175, 120, 60}}};
    (*m)[ObjectClass::kTeddy] = {
        V{150, 95, 55}, {V{150, 95, 55}, V{200, 160, 110}, V{100, 65, 40}, V{235, 225, 210}}};
    (*m)[ObjectClass::kLego] = {V{210, 20, 30}, with_first(V{210, 20, 30}, blocks)};
    (*m)[ObjectClass::kCuboid] = {V{30, 90, 220}, with_first(V{30, 90, 220}, blocks)};
    (*m)[ObjectClass::kCylinder] = {V{250, 130, 20}, with_first(V{250, 130, 20}, blocks)};
    (*m)[ObjectClass::kSemiCylinder] = {V{140, 60, 200}, with_first(V{140, 60, 200}, blocks)};
    (*m)[ObjectClass::kBall] = {V{230, 60, 150}, with_first(V{230, 60, 150}, blocks)};
    (*m)[ObjectClass::kTriangular] = {V{40, 180, 90}, with_first(V{40, 180, 90}, blocks)};
    (*m)[ObjectClass::kHammer] = {
        V{190, 140, 80}, {V{190, 140, 80}, V{40, 40, 40}, V{210, 40, 40}, V{240, 210, 30}}};
    (*m)[ObjectClass::kScissors] = {V{220, 40, 40}, with_first(V{220, 40, 40}, handles)};
    (*m)[ObjectClass::kScrewdriver] = {V{240, 220, 30}, with_first(V{240, 220, 30}, handles)};
    (*m)[ObjectClass::kSpatula] = {
        V{60, 160, 200}, {V{60, 160, 200}, V{210, 40, 40}, V{40, 40, 40}, V{150, 150, 150}}};
    (*m)[ObjectClass::kPliers] = {V{30, 60, 200}, with_first(V{30, 60, 200}, handles)};
    return m;
  }();
  static const InstanceColourChoices kNone{};
  const auto it = kChoices->find(object_class);
  return it == kChoices->end() ? kNone : it->second;
}

}  // namespace clasp::sim
