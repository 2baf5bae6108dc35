# Perception library tests: colour names for instruction words (the parse itself is tested in
# tests/common), segmentation, classifier, perceiver.
clasp_test(perception_instruction_test SOURCES instruction_test.cc LIBS clasp_perception
  TIMEOUT 60)
clasp_test(perception_geometric_test SOURCES geometric_test.cc LIBS clasp_perception TIMEOUT 60)
clasp_test(perception_classifier_test SOURCES classifier_test.cc LIBS clasp_perception TIMEOUT 120)
clasp_test(perception_perceiver_test SOURCES perceiver_test.cc LIBS clasp_perception TIMEOUT 60)
# Held-out evaluation on 200 simulator-rendered cluttered scenes (default pathway vs ground truth),
# ideal and realistic sensing (about 20 s of CPU; minutes of wall time on a loaded machine).
clasp_test(perception_sim_eval_test SOURCES sim_eval_test.cc
  LIBS clasp_perception clasp_simulator_view LABELS eval TIMEOUT 400)
if(TARGET perception_sim_eval_test)
  target_compile_definitions(perception_sim_eval_test PRIVATE
    CLASP_PERCEPTION_MODEL="${PROJECT_SOURCE_DIR}/services/perception/model/classifier.yml.gz")
endif()
# The foreground's depth-noise handling on drawn scenes (noise, holes, a calibration error).
clasp_test(perception_depth_noise_test SOURCES depth_noise_test.cc LIBS clasp_perception
  TIMEOUT 60)
# Touching objects (issue 11): simulator-rendered pairs side by side and piles in the zones,
# perceived by the default pathway; separate instances with the right classes.
clasp_test(perception_touching_objects_test SOURCES touching_objects_test.cc
  LIBS clasp_perception clasp_simulator_view LABELS eval TIMEOUT 120)
if(TARGET perception_touching_objects_test)
  target_compile_definitions(perception_touching_objects_test PRIVATE
    CLASP_PERCEPTION_MODEL="${PROJECT_SOURCE_DIR}/services/perception/model/classifier.yml.gz")
endif()
