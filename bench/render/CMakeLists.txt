clasp_bench(render_bench SOURCES render_bench.cc LIBS clasp_render)
