add_executable(volstyle main.cpp commands_engine.cpp commands_jobs.cpp commands_demo.cpp commands_colour.cpp commands_frames.cpp)
target_link_libraries(volstyle PRIVATE volstyle_runner volstyle_jobs volstyle_engine CLI11::CLI11 spdlog::spdlog)
install(TARGETS volstyle RUNTIME DESTINATION bin)
