# Builds the abi3 core: `make PYTHON=/path/to/python3.11+`.
# One binary, Py_LIMITED_API 3.11, loads in Python 3.11 and 3.13 alike.
PYTHON ?= python3
PY_INCLUDE := $(shell $(PYTHON) -c "import sysconfig; print(sysconfig.get_paths()['include'])")
CC ?= cc
# -fpeel-loops: the BVH build's loops over bins and axes unrolled whole
# (8.5% fewer instructions, build 0.94-0.96x; rays and paths within the noise).
OPT ?= -O2 -fpeel-loops
CFLAGS ?= $(OPT) -g -std=c11 -Wall -Wextra -Wno-missing-field-initializers -fPIC -fvisibility=hidden \
          -fno-math-errno -D_DEFAULT_SOURCE
LDFLAGS ?=
SRC := module.c testing.c integrator.c bvh_build.c bvh.c curve.c instance.c motion.c camera.c bsdf.c hair.c microfacet.c lights.c light_tree.c environment.c texture.c svm.c volume.c
HDR := $(wildcard *.h)
OUT ?= ../_core.abi3.so

$(OUT): $(SRC) $(HDR) Makefile
	$(CC) $(CFLAGS) -pthread -I$(PY_INCLUDE) -shared -o $@ $(SRC) $(LDFLAGS) -lm

clean:
	rm -f $(OUT)
.PHONY: clean
