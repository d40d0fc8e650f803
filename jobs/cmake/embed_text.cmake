# cmake -DINPUT=file.json -DOUTPUT=file.cpp -DSYMBOL=kName -P embed_text.cmake
#
# Writes a C++ source defining
#   namespace volstyle::jobs::embedded { extern const unsigned char SYMBOL[] = {...}; }
# holding the bytes of INPUT followed by a NUL. Bytes are written as a hex
# array, so no quoting or raw-string delimiter can collide with the content.
if(NOT INPUT OR NOT OUTPUT OR NOT SYMBOL)
  message(FATAL_ERROR "embed_text.cmake: INPUT, OUTPUT and SYMBOL are required")
endif()
file(READ "${INPUT}" content HEX)
string(REGEX REPLACE "([0-9a-f][0-9a-f])" "0x\\1," body "${content}")
# Break the array into lines of 32 bytes for readable diffs of generated code.
string(REGEX REPLACE "((0x[0-9a-f][0-9a-f],){32})" "\\1\n" body "${body}")
get_filename_component(input_name "${INPUT}" NAME)
set(text "// Generated from ${input_name} by embed_text.cmake. Do not edit.\n")
string(APPEND text "namespace volstyle::jobs::embedded {\n")
string(APPEND text "extern const unsigned char ${SYMBOL}[];\n")
string(APPEND text "const unsigned char ${SYMBOL}[] = {\n${body}0x00};\n")
string(APPEND text "}  // namespace volstyle::jobs::embedded\n")
file(WRITE "${OUTPUT}.tmp" "${text}")
file(COPY_FILE "${OUTPUT}.tmp" "${OUTPUT}" ONLY_IF_DIFFERENT)
file(REMOVE "${OUTPUT}.tmp")
