# The least-squares solvers (header templates over a Space, see space.hpp) and
# the double-precision host Space used as the reference and by the tests.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)

add_library(volstyle_solve STATIC
  bounded_lsq.cpp
  host_space.cpp
)
target_include_directories(volstyle_solve PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_compile_features(volstyle_solve PUBLIC cxx_std_20)
target_link_libraries(volstyle_solve PUBLIC Eigen3::Eigen fmt::fmt)
