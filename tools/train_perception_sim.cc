// clasp-train-perception: trains perception's object classifier on scenes rendered by the
// simulator, and writes the model file that clasp-perception loads. Reproducible: the same
// seeds give the same scenes, samples and forest.
//
//   clasp-train-perception --out services/perception/model/classifier.yml.gz
//       [--scenes 300 --first_seed 1000 --profiles ideal,realistic]
//
// Each scene is rendered under every sensing profile of --profiles (docs/SENSING.md): the
// realistic one gives the classifier noisy depth, holes, per-instance colours and a camera
// with a calibration error, so that it learns shape and depth rather than class colours.
//
// Training scenes use seeds [first_seed, first_seed + scenes); the evaluation in
// tests/perception/sim_eval_test.cc uses seeds below 1000, so the two never overlap.

#include <cstdio>
#include <optional>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "services/perception/object_classifier.h"
#include "services/perception/training_data.h"
#include "services/simulator/world.h"
#include "services/simulator/world_render.h"

ABSL_FLAG(std::string, out, "", "Model file to write (required)");
ABSL_FLAG(int, scenes, 300, "Number of training scenes");
ABSL_FLAG(int64_t, first_seed, 1000, "Seed of the first training scene");
ABSL_FLAG(std::vector<std::string>, profiles, std::vector<std::string>({"ideal", "realistic"}),
          "Sensing profiles to render each scene under (ideal, realistic)");
ABSL_FLAG(std::vector<std::string>, sizes, std::vector<std::string>({"512", "128"}),
          "Square image sizes to render each scene at");

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage("clasp-train-perception --out FILE [--scenes N] [--first_seed S]");
  absl::ParseCommandLine(argc, argv);
  const std::string out = absl::GetFlag(FLAGS_out);
  if (out.empty()) {
    std::fprintf(stderr, "error: --out is required\n");
    return 1;
  }
  std::vector<int> sizes;
  for (const std::string& s : absl::GetFlag(FLAGS_sizes)) sizes.push_back(std::stoi(s));

  using clasp::sim::SensingProfile;
  std::vector<SensingProfile> profiles;
  for (const std::string& p : absl::GetFlag(FLAGS_profiles)) {
    const std::optional<SensingProfile> profile = clasp::sim::SensingProfileFromName(p);
    if (!profile) {
      std::fprintf(stderr, "error: --profiles: unknown profile '%s' (ideal, realistic)\n",
                   p.c_str());
      return 1;
    }
    profiles.push_back(*profile);
  }
  if (profiles.empty() || sizes.empty()) {
    std::fprintf(stderr, "error: --profiles and --sizes must not be empty\n");
    return 1;
  }

  using namespace clasp;  // NOLINT
  const int scenes = absl::GetFlag(FLAGS_scenes);
  const int64_t first_seed = absl::GetFlag(FLAGS_first_seed);
  int next = 0;
  int64_t seed = first_seed;
  int size_index = 0, profile_index = 0;
  std::uint64_t scene_seed = 0;
  sim::World world;
  // One labelled frame per (scene, profile, size): the simulator's instance ids label the
  // segments. The scene is reset once per profile (same layout, that profile's draws).
  perception::FrameSource source =
      [&]() -> absl::StatusOr<std::optional<perception::LabelledFrame>> {
    if (next >= scenes) return std::optional<perception::LabelledFrame>();
    if (size_index == 0) {
      // A seed whose layout does not fit on the table is skipped (deterministically).
      for (bool fitted = false; !fitted;) {
        if (profile_index == 0) scene_seed = static_cast<std::uint64_t>(seed++);
        sim::ResetRequest reset;
        reset.seed = scene_seed;
        reset.num_objects = 0;  // random 1..10
        reset.sensing = profiles[profile_index];
        absl::StatusOr<std::vector<sim::ObjectState>> objects = world.Reset(reset);
        fitted = objects.ok();
        // Another profile of a scene that fitted has the same layout: it fits too.
        if (!fitted && (profile_index > 0 || !absl::IsResourceExhausted(objects.status()))) {
          return objects.status();
        }
      }
    }
    const int px = sizes[size_index];
    absl::StatusOr<CameraModel> camera = sim::DefaultCamera(px, px, 0.0);
    if (!camera.ok()) return camera.status();
    absl::StatusOr<sim::SensedFrame> sensed = sim::RenderSensed(world, *camera);
    if (!sensed.ok()) return sensed.status();
    absl::StatusOr<sim::GroundTruth> gt = world.GetGroundTruth();
    if (!gt.ok()) return gt.status();
    perception::LabelledFrame labelled;
    labelled.rgb = sensed->frame.rgb;
    labelled.depth = sensed->frame.depth;
    labelled.camera = sensed->reported_camera;  // what perception would be handed
    labelled.instance_ids = sensed->frame.instance;
    for (const sim::ObjectState& o : gt->objects) labelled.classes.push_back(o.object_class);
    if (++size_index == static_cast<int>(sizes.size())) {
      size_index = 0;
      if (++profile_index == static_cast<int>(profiles.size())) {
        profile_index = 0;
        ++next;
      }
    }
    return std::optional<perception::LabelledFrame>(std::move(labelled));
  };
  perception::HarvestOptions harvest;
  absl::StatusOr<std::vector<perception::TrainingSample>> samples =
      perception::CollectSamples(source, harvest);
  if (!samples.ok()) {
    std::fprintf(stderr, "error: %s\n", samples.status().ToString().c_str());
    return 1;
  }
  std::printf("harvested %zu samples from %d scenes\n", samples->size(), scenes);
  absl::StatusOr<perception::ObjectClassifier> model =
      perception::ObjectClassifier::Train(*samples);
  if (!model.ok()) {
    std::fprintf(stderr, "error: %s\n", model.status().ToString().c_str());
    return 1;
  }
  absl::StatusOr<double> train_accuracy = model->Accuracy(*samples);
  if (train_accuracy.ok()) std::printf("training-set accuracy %.3f\n", *train_accuracy);
  if (absl::Status s = model->Save(out); !s.ok()) {
    std::fprintf(stderr, "error: %s\n", s.ToString().c_str());
    return 1;
  }
  std::printf("wrote %s\n", out.c_str());
  return 0;
}
