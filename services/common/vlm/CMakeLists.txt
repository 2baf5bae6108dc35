# The OpenAI-compatible chat client shared by the reasoner's and the judger's VLM backends,
# and the helpers both build their messages with. No gRPC here.
clasp_library(clasp_vlm
  SOURCES chat_client.cc image_data_url.cc markdown_fence.cc
  LIBS absl::status absl::statusor absl::strings absl::time nlohmann_json::nlohmann_json
       CURL::libcurl opencv_core opencv_imgproc opencv_imgcodecs)
