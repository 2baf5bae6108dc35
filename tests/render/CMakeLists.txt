clasp_test(render_tessellation_test SOURCES tessellation_test.cc LIBS clasp_render TIMEOUT 60)
clasp_test(render_renderer_test SOURCES renderer_test.cc LIBS clasp_render Threads::Threads
  TIMEOUT 60)
