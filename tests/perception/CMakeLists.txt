# Perception library tests: instruction parsing, resolver, segmentation, classifier, perceiver.
clasp_test(perception_instruction_test SOURCES instruction_test.cc LIBS clasp_perception
  TIMEOUT 60)
clasp_test(perception_geometric_test SOURCES geometric_test.cc LIBS clasp_perception TIMEOUT 60)
clasp_test(perception_classifier_test SOURCES classifier_test.cc LIBS clasp_perception TIMEOUT 120)
clasp_test(perception_perceiver_test SOURCES perceiver_test.cc LIBS clasp_perception TIMEOUT 60)
