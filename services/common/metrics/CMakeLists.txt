# Process-wide Prometheus metrics (prometheus-cpp core + pull), behind a small interface that
# pure libraries may use: no gRPC here, and prometheus-cpp headers stay out of metrics.h.
find_package(prometheus-cpp CONFIG REQUIRED)
# Imported targets are directory-scoped; every service directory links clasp_metrics.
set_target_properties(prometheus-cpp::core prometheus-cpp::pull PROPERTIES IMPORTED_GLOBAL TRUE)

clasp_library(clasp_metrics
  SOURCES metrics.cc metrics_flags.cc
  LIBS absl::status absl::statusor absl::strings absl::time absl::flags spdlog::spdlog)
target_link_libraries(clasp_metrics PRIVATE prometheus-cpp::core prometheus-cpp::pull)
