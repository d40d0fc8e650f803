# The volstyle engine: two libraries, volstyle_io (files in and out, no device)
# and volstyle_engine (Vulkan context, scene, operators — device W/Wᵀ and their
# CPU twin side by side —, linear algebra, solver, reports) built on it.
add_subdirectory(solve)

# Files in and out, no device: the sparse volume and its VDB reader/writer,
# images, target paintings, colour management. Its own library so that the
# loaders' fuzz targets (tests/fuzz) and their CI run build only this part.
add_library(volstyle_io STATIC
  core/version.cpp
  volume/sparse_grid.cpp
  volume/medium.cpp
  volume/vdb_io.cpp
  volume/vdb_preflight.cpp
  volume/refractive_index.cpp
  io/image_io.cpp
  io/image_preflight.cpp
  io/target_image.cpp
  colour/colour_config.cpp
  colour/chromaticities.cpp
)
target_include_directories(volstyle_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(volstyle_io PUBLIC VOLSTYLE_VERSION="${PROJECT_VERSION}")
# The shipped OpenColorIO config (colour/volstyle.ocio) is embedded as a string
# so an installed binary needs no repo files; re-run CMake when it changes.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/colour/volstyle.ocio VOLSTYLE_OCIO_CONFIG_TEXT)
configure_file(colour/shipped_config_text.hpp.in
  ${CMAKE_CURRENT_BINARY_DIR}/generated/colour/shipped_config_text.hpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS colour/volstyle.ocio colour/shipped_config_text.hpp.in)
target_include_directories(volstyle_io PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(volstyle_io PUBLIC
  OpenVDB::openvdb OpenImageIO::OpenImageIO OpenColorIO::OpenColorIO spdlog::spdlog fmt::fmt Threads::Threads)
if(TARGET glm::glm)
  target_link_libraries(volstyle_io PUBLIC glm::glm)
endif()

# The device side and everything built on it: Vulkan context, scene, operators
# (device W/Wᵀ and their CPU twin side by side), linear algebra, solver, reports.
add_library(volstyle_engine STATIC
  vk/context.cpp
  vk/device_selection.cpp
  vk/buffer.cpp
  vk/fault_injection.cpp
  vk/kernel.cpp
  vk/gpu_layout_checks.cpp
  volume/generate.cpp
  scene/camera.cpp
  scene/lighting.cpp
  operators/march_settings.cpp
  operators/device_scene.cpp
  operators/ray_operator.cpp
  operators/adjoint_gather.cpp
  operators/texel_views.cpp
  operators/cpu_twin.cpp
  operators/multiple_scattering.cpp
  operators/storage_precision.cpp
  operators/half_packer.cpp
  operators/storage_decision.cpp
  operators/refraction.cpp
  linalg/device_vectors.cpp
  solve/device_space.cpp
  stylize/stylize.cpp
  stylize/scattering_passes.cpp
  stylize/residual_causes.cpp
  stylize/failure_checks.cpp
  stylize/auto_settings.cpp
  volume/resample.cpp
  scene/dcc_camera.cpp
  report/raster.cpp
  report/contact_sheet.cpp
  report/turntable.cpp
  report/convergence_plot.cpp
  report/plot_style.cpp
  report/pareto_chart.cpp
)
target_include_directories(volstyle_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(volstyle_engine PUBLIC
  volstyle_io volstyle_shaders Vulkan::Vulkan volstyle_solve spdlog::spdlog fmt::fmt Threads::Threads)
# Text on report images (engine/report/raster.cpp) is drawn with FreeType
# (Debian libfreetype-dev).
find_package(Freetype REQUIRED)
target_link_libraries(volstyle_engine PRIVATE Freetype::Freetype)
