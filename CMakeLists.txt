cmake_minimum_required(VERSION 3.18)
project(mdi_comp_core LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
find_package(OpenMP COMPONENTS C)

# The pure native core: no Python, no USD, no EXR.
add_library(mdi_core STATIC
  nodes/src/util.c
  nodes/src/mesh.c
  nodes/src/raster.c
  nodes/src/camera.c
  nodes/src/footprint.c
  nodes/src/weights.c
  nodes/src/cull.c
  nodes/src/shadow.c
  nodes/src/ray.c
  nodes/src/baselines.c
  nodes/src/denoise.c
  nodes/src/exr_zip.c)
target_include_directories(mdi_core PUBLIC nodes/include)
# Hidden symbols: calls between the core's files bind directly instead of through the PLT.
set_target_properties(mdi_core PROPERTIES POSITION_INDEPENDENT_CODE ON C_VISIBILITY_PRESET hidden)
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  # -fno-fast-math and no FMA contraction keep results identical across machines and thread counts.
  target_compile_options(mdi_core PRIVATE -O3 -Wall -Wextra -fno-fast-math -ffp-contract=off)
  # No errno from sqrt and no FP traps (the core reads neither) change no value, but let the
  # compiler turn the footprint batches' selects into SIMD blends (elsewhere it made the
  # node's branchy loops slower: the louvres stage 20 %).
  set_source_files_properties(nodes/src/footprint.c PROPERTIES COMPILE_OPTIONS
                              "-fno-math-errno;-fno-trapping-math")
endif()
# x86-64-v2 (SSE4.2, every x86-64 CPU since 2009): the floors of the node's inner loops become
# one instruction (5-9 % of the node's time). The same results either way (no FMA there);
# -Ccmake.define.MDI_X86_64_V2=OFF builds for older CPUs.
option(MDI_X86_64_V2 "Build the core for x86-64-v2 on x86-64" ON)
if(MDI_X86_64_V2 AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  include(CheckCCompilerFlag)
  check_c_compiler_flag(-march=x86-64-v2 MDI_HAS_X86_64_V2)
  if(MDI_HAS_X86_64_V2)
    target_compile_options(mdi_core PRIVATE -march=x86-64-v2)
  endif()
endif()
include(CheckIPOSupported)
check_ipo_supported(RESULT MDI_HAS_IPO OUTPUT MDI_IPO_MSG LANGUAGES C)
if(MDI_HAS_IPO)
  set_property(TARGET mdi_core PROPERTY INTERPROCEDURAL_OPTIMIZATION ON)
endif()
if(OpenMP_C_FOUND)
  target_link_libraries(mdi_core PUBLIC OpenMP::OpenMP_C)
endif()
find_library(MATH_LIBRARY m)
if(MATH_LIBRARY)
  target_link_libraries(mdi_core PUBLIC ${MATH_LIBRARY})
endif()

# The one binding file.
python_add_library(_core MODULE nodes/python/_core.c WITH_SOABI)
target_link_libraries(_core PRIVATE mdi_core)
install(TARGETS _core DESTINATION mdi_comp)

# The MdiShadowAPI USD schema plugin, inside the package (mdi_comp.schema.schema_path()).
install(DIRECTORY usd_schemas/mdiShadow DESTINATION mdi_comp/usd_schemas
        FILES_MATCHING PATTERN "*.usda" PATTERN "*.json")

# C unit tests of the core (ctest), built on request: cmake -DMDI_BUILD_TESTS=ON
option(MDI_BUILD_TESTS "Build the C unit tests" OFF)
if(MDI_BUILD_TESTS)
  enable_testing()
  add_executable(test_core nodes/tests/test_core.c)
  target_link_libraries(test_core PRIVATE mdi_core)
  add_test(NAME test_core COMMAND test_core)
endif()
