# Perception library tests: instruction parsing, resolver, segmentation, classifier, perceiver.
clasp_test(perception_instruction_test SOURCES instruction_test.cc LIBS clasp_perception
  TIMEOUT 60)
