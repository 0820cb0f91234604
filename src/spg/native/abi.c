/* The library's identity: which sources it was built from (spg/native/build.py stamps the hash),
 * and the version of the calling conventions that spg/native/__init__.py expects. */

#ifndef SPG_NATIVE_SOURCES
#error "build with spg/native/build.py, which defines SPG_NATIVE_SOURCES"
#endif

#define SPG_NATIVE_ABI 1

int spg_native_abi(void) { return SPG_NATIVE_ABI; }

const char *spg_native_sources(void) { return SPG_NATIVE_SOURCES; }
