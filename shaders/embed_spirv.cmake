# cmake -DSPV=in.spv -DOUT=out.cpp -DNAME=symbol -P embed_spirv.cmake
# Turns a SPIR-V binary into a C++ array of 32-bit words (little-endian on disk).
file(READ ${SPV} hex HEX)
string(LENGTH "${hex}" nhex)
math(EXPR nwords "${nhex} / 8")
string(REGEX REPLACE "([0-9a-f][0-9a-f])([0-9a-f][0-9a-f])([0-9a-f][0-9a-f])([0-9a-f][0-9a-f])"
       "0x\\4\\3\\2\\1," words "${hex}")
string(REGEX REPLACE "((0x[0-9a-f]+,){8})" "\\1\n" words "${words}")
file(WRITE ${OUT} "// generated from ${SPV}\n#include <cstddef>\n#include <cstdint>\nnamespace volstyle::shaders {\nextern const uint32_t ${NAME}_spv[] = {\n${words}};\nextern const size_t ${NAME}_spv_words = ${nwords};\n}\n")
