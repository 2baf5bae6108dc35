#include "services/common/scene.h"

namespace clasp {
namespace {
constexpr const char* kClassNames[] = {
    "unknown", "banana",   "duck",     "lego",        "pear",    "teddy",
    "cuboid",  "cylinder", "semi_cylinder", "ball",   "triangular",
    "hammer",  "scissors", "screwdriver",   "spatula", "pliers"};
}  // namespace

const char* ObjectClassName(ObjectClass c) {
  const int i = static_cast<int>(c);
  if (i < 0 || i > kNumObjectClasses) return "unknown";
  return kClassNames[i];
}

ObjectClass ObjectClassFromName(const std::string& name) {
  for (int i = 1; i <= kNumObjectClasses; ++i) {
    if (name == kClassNames[i]) return static_cast<ObjectClass>(i);
  }
  return ObjectClass::kUnknown;
}

Category CategoryOf(ObjectClass c) {
  const int i = static_cast<int>(c);
  if (i >= 1 && i <= 5) return Category::kToys;
  if (i >= 6 && i <= 10) return Category::kBlocks;
  if (i >= 11 && i <= 15) return Category::kTools;
  return Category::kUnknown;
}

const char* CategoryName(Category c) {
  switch (c) {
    case Category::kToys: return "toys";
    case Category::kBlocks: return "blocks";
    case Category::kTools: return "tools";
    default: return "unknown";
  }
}

Category CategoryFromName(const std::string& name) {
  if (name == "toys") return Category::kToys;
  if (name == "blocks") return Category::kBlocks;
  if (name == "tools") return Category::kTools;
  return Category::kUnknown;
}

}  // namespace clasp
