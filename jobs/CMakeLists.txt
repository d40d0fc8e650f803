# volstyle_jobs: the JSON boundary (schema, typed spec, validation), the spool
# (file queue), the worker loop, progress/logging conventions. No engine
# dependency: the engine plugs in through jobs/service/executor.hpp.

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
  # spec/: the job spec, its schema checks and JSON limits
  spec/json_limits.cpp
  spec/schema_validation.cpp
  spec/spec.cpp
  # service/: the spool, the worker loop, results, progress, crash notes
  service/crash_note.cpp
  service/durable_fs.cpp
  service/progress.cpp
  service/result.cpp
  service/spool.cpp
  service/worker.cpp
  # farm/: frame sequences and Slurm job arrays
  farm/child_output.cpp
  farm/frame_jobs.cpp
  farm/frames.cpp
  farm/slurm.cpp
  farm/slurm_submit.cpp
  # guards/: path confinement, resource limits, output collisions
  guards/confinement.cpp
  guards/duplicate_outputs.cpp
  guards/resource_limits.cpp
  ${_jobs_generated})

# Headers are included as "jobs/spec/spec.hpp": the repository root is the include root.
target_include_directories(volstyle_jobs PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_compile_features(volstyle_jobs PUBLIC cxx_std_20)
if(PROJECT_VERSION)
  target_compile_definitions(volstyle_jobs PRIVATE VOLSTYLE_VERSION="${PROJECT_VERSION}")
endif()
target_link_libraries(volstyle_jobs
  PUBLIC nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt Threads::Threads
  PRIVATE valijson PkgConfig::RE2)

# The engine-backed executor (jobs/run/runner.cpp): the only part of jobs/ that
# links the engine, so everything above stays testable without a device.
# guards/volume_footprint.cpp reads VDB headers through the engine, so it is built here.
add_library(volstyle_runner STATIC run/runner.cpp run/engine_bridge.cpp run/auto_plan.cpp run/job_outputs.cpp
                                   guards/volume_footprint.cpp)
target_link_libraries(volstyle_runner PUBLIC volstyle_jobs volstyle_engine)
