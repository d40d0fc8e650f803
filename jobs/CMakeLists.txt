# volstyle_jobs: the JSON boundary (schema, typed spec, validation), the spool
# (file queue), the worker loop, progress/logging conventions. No engine
# dependency: the engine plugs in through jobs/executor.hpp.

set(_jobs_schemas job result)
set(_jobs_generated)
foreach(_name IN LISTS _jobs_schemas)
  set(_in  ${CMAKE_CURRENT_SOURCE_DIR}/schema/${_name}.schema.json)
  set(_out ${CMAKE_CURRENT_BINARY_DIR}/generated/${_name}_schema_embedded.cpp)
  if(_name STREQUAL "job")
    set(_symbol kJobSchemaJson)
  else()
    set(_symbol kResultSchemaJson)
  endif()
  add_custom_command(
    OUTPUT ${_out}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/generated
    COMMAND ${CMAKE_COMMAND} -DINPUT=${_in} -DOUTPUT=${_out} -DSYMBOL=${_symbol}
            -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_text.cmake
    DEPENDS ${_in} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_text.cmake
    COMMENT "Embedding jobs/schema/${_name}.schema.json"
    VERBATIM)
  list(APPEND _jobs_generated ${_out})
endforeach()

add_library(volstyle_jobs STATIC
  child_output.cpp
  crash_note.cpp
  durable_fs.cpp
  frame_jobs.cpp
  frames.cpp
  progress.cpp
  result.cpp
  schema_validation.cpp
  spec.cpp
  spool.cpp
  worker.cpp
  # Hostile inputs (issue 8): path confinement and resource limits.
  confinement.cpp
  duplicate_outputs.cpp
  json_limits.cpp
  resource_limits.cpp
  # Farm (issue 9): Slurm job arrays (script text; sbatch submission).
  slurm.cpp
  slurm_submit.cpp
  ${_jobs_generated})

# Headers are included as "jobs/spec.hpp": the repository root is the include root.
target_include_directories(volstyle_jobs PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_compile_features(volstyle_jobs PUBLIC cxx_std_20)
if(PROJECT_VERSION)
  target_compile_definitions(volstyle_jobs PRIVATE VOLSTYLE_VERSION="${PROJECT_VERSION}")
endif()
target_link_libraries(volstyle_jobs
  PUBLIC nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt Threads::Threads
  PRIVATE valijson PkgConfig::RE2)

# The engine-backed executor (jobs/runner.cpp): the only part of jobs/ that
# links the engine, so everything above stays testable without a device.
add_library(volstyle_runner STATIC runner.cpp engine_bridge.cpp auto_plan.cpp job_outputs.cpp volume_footprint.cpp)
target_link_libraries(volstyle_runner PUBLIC volstyle_jobs volstyle_engine)
