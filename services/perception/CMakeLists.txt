# perception service: the pure library lives here; the gRPC adapter and main in grpc/.
clasp_library(clasp_perception
  SOURCES target_resolver.cc table_plane.cc foreground.cc instance_segmentation.cc
          instance_description.cc part_joining.cc object_classifier.cc semantic_pathway.cc
          perceiver.cc synthetic_scene.cc training_data.cc
  LIBS clasp_common clasp_language absl::status absl::statusor absl::strings absl::str_format
       Eigen3::Eigen nlohmann_json::nlohmann_json ${OpenCV_LIBS})

# Trains the object classifier from dataset directories and/or synthetic scenes.
clasp_binary(clasp-perception-train SOURCES train_main.cc LIBS clasp_perception)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
