cmake_minimum_required(VERSION 3.18)
project(lfdvr LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)

nanobind_add_module(_core NB_STATIC
  src/core/bindings.cpp
  src/core/ess.cpp
  src/core/plan.cpp
  src/core/prepare.cpp
  src/core/cpu_render.cpp
  src/core/rank_render.cpp
  src/core/launch_arrays.cpp
  src/core/simd_run.cpp)
target_include_directories(_core PRIVATE src/lfdvr/kernels src/core)
# -ffp-contract=off: the CPU is the reference; no fused multiply-adds, so the
# CUDA software path (compiled with --fmad=false) takes the same roundings.
target_compile_options(_core PRIVATE -O3 -ffp-contract=off -fno-math-errno)
# x86-64-v2 (SSE4.1, every x86 CPU since about 2009): floorf and ceilf become
# one instruction instead of a libm call in the per-sample code.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=x86-64-v2 LFDVR_HAS_X86_64_V2)
  if(LFDVR_HAS_X86_64_V2)
    target_compile_options(_core PRIVATE -march=x86-64-v2)
  endif()
endif()
target_link_libraries(_core PRIVATE OpenMP::OpenMP_CXX)
install(TARGETS _core LIBRARY DESTINATION lfdvr)
