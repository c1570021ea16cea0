# hexgrad: tensors + autograd (tensor/), layers (nn/), geometry losses (losses/), meshes (mesh/,
# with images in mesh/image/ and FE decks in mesh/fea/), and the valve application (apps/valve/).
#
#   make            optimized libraries and bin/valve
#   make test       build and run the cmocka suite (tests/test_*.c)
#   make SAN=1 test the same under AddressSanitizer + UBSan (build-san/)
#   make check      both of the above, then the MPI build's test under mpirun: what CI runs
#   make bench      speed figures, one `name: value unit` per line
#   make valgrind   the suite under valgrind memcheck
#   make install    PREFIX=P (default /usr/local): libhexgrad.a/.so, include/hexgrad/, hexgrad.pc
#   make install-check  install into a temporary prefix and build the examples through pkg-config
#
# Each layer is its own static library, linked in dependency order, so a layer builds and
# tests on its own: tests/test_<layer>_*.c links that layer and the ones below it.

CC      ?= cc
SAN     ?= 0
OPT     ?= -O3
# -Wformat=2 -Werror=format-nonliteral -Werror=format-security: a format string is a literal
# (or a printf-like function's own format parameter), so no file name, case name or label from
# a user ever reaches a format argument (issue 20); the build fails otherwise.
CFLAGS_COMMON = -std=c11 -D_GNU_SOURCE -Wall -Wextra -Wno-unused-parameter -fopenmp -g \
                -Wformat=2 -Werror=format-nonliteral -Werror=format-security \
                -I. -Itensor -I/usr/include/nifti -MMD -MP
ifeq ($(FUZZ),1)
  # libFuzzer harnesses (tests/fuzz/): every object instrumented for coverage + ASan/UBSan.
  CC      := clang
  B       := build-fuzz
  CFLAGS  := $(CFLAGS_COMMON) -O1 -Wno-pass-failed -fsanitize=fuzzer-no-link,address,undefined \
             -fno-omit-frame-pointer -fno-sanitize-recover=undefined
  # (-fsanitize-link-c++-runtime: the clang C driver links the harnesses, mesh/image/dicom.cc is C++)
  LDSAN   := -fsanitize=address,undefined -fsanitize-link-c++-runtime
else ifeq ($(SAN),1)
  B       := build-san
  CFLAGS  := $(CFLAGS_COMMON) -O1 -fsanitize=address,undefined -fno-omit-frame-pointer \
             -fno-sanitize-recover=undefined
  LDSAN   := -fsanitize=address,undefined
else
  B       := build
  CFLAGS  := $(CFLAGS_COMMON) $(OPT)
  LDSAN   :=
endif
# make PIC=1: position-independent objects in their own folder (build-pic/), for the shared
# library libhexgrad.so that `make install` builds.
PIC     ?= 0
ifeq ($(PIC),1)
  B       := build-pic
  CFLAGS  += -fPIC
endif
# make MPI=1: the data-parallel build (docs/mpi.md) with mpicc and -DVALVE_MPI, in its own
# folder (build-mpi/); it makes bin/valve-mpi, and its test and bench run under mpirun.
MPI     ?= 0
ifeq ($(MPI),1)
  CC      := mpicc
  B       := $(B)-mpi
  CFLAGS  += -DVALVE_MPI
endif
# mesh/image/dicom.cc is C++ (DCMTK's API): compiled with the C flags but C++17, linked with -lstdc++;
# with hidden visibility, so that only its C interface (mesh/image/dicom.h) is visible outside it.
CXX    ?= g++
ifeq ($(FUZZ),1)
  CXX := clang++
endif
CXXFLAGS = $(filter-out -std=c11,$(CFLAGS)) -std=c++17 -fvisibility=hidden -fvisibility-inlines-hidden
DCMTK_LIBS = -ldcmjpls -ldcmjpeg -ldcmimage -ldcmimgle -ldcmdata -loflog -lofstd
LDLIBS  = -lopenblas -lniftiio -lznz -lz -lpng -lcjson $(DCMTK_LIBS) -lstdc++ -lm
LDFLAGS = -fopenmp $(LDSAN)

LAYERS := tensor nn losses mesh
# a layer's sources: its folder and the units inside it (mesh/image/, mesh/fea/), one level down
src_of  = $(wildcard $(1)/*.c $(1)/*.cc $(1)/*/*.c $(1)/*/*.cc)
obj_of  = $(patsubst %,$(B)/obj/%.o,$(basename $(call src_of,$(1))))

lib_tensor := $(B)/libhg_tensor.a
lib_nn     := $(B)/libhg_nn.a
lib_losses := $(B)/libhg_losses.a
lib_mesh   := $(B)/libhg_mesh.a
# Link order: a layer before the layers it uses.
libs_tensor := $(lib_tensor)
libs_nn     := $(lib_nn) $(lib_tensor)
libs_losses := $(lib_losses) $(lib_nn) $(lib_tensor)
libs_mesh   := $(lib_mesh) $(lib_tensor)
libs_app    := $(lib_losses) $(lib_nn) $(lib_mesh) $(lib_tensor)

APP_SRC := $(wildcard apps/valve/*.c)
APP_OBJ := $(patsubst %.c,$(B)/obj/%.o,$(APP_SRC))
APP_LIB := $(B)/libhg_valveapp.a
APP_LIB_OBJ := $(filter-out $(B)/obj/apps/valve/main.o,$(APP_OBJ))

EXAMPLE_BIN := $(patsubst examples/%.c,$(B)/examples/%,$(wildcard examples/*.c))
TEST_SRC := $(wildcard tests/test_*.c)
TEST_BIN := $(patsubst tests/%.c,$(B)/tests/%,$(TEST_SRC))
BENCH_SRC := $(filter-out bench/bench_mpi.c,$(wildcard bench/bench_*.c))

VALVE_BIN := bin/valve
ifeq ($(SAN),1)  # the sanitized binary has its own name: bin/valve stays the optimized one
  VALVE_BIN := bin/valve-san
endif
ifeq ($(MPI),1)  # only what runs under MPI: the trainer, its test, its bench
  VALVE_BIN := bin/valve-mpi
  TEST_BIN  := $(B)/tests/test_app_mpi
  BENCH_SRC := bench/bench_mpi.c
endif
BENCH_BIN := $(patsubst bench/%.c,$(B)/bench/%,$(BENCH_SRC))

.PHONY: all test check bench valgrind clean
all: $(lib_tensor) $(lib_nn) $(lib_losses) $(lib_mesh) $(if $(APP_SRC),$(VALVE_BIN)) $(EXAMPLE_BIN)

$(B)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -c $< -o $@
$(B)/obj/%.o: %.cc
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -c $< -o $@
# losses/: sqrt without errno, so that the batched 3x3 SVD loops vectorize.
$(B)/obj/losses/%.o: CFLAGS += -fno-math-errno

$(lib_tensor): $(call obj_of,tensor)
$(lib_nn):     $(call obj_of,nn)
$(lib_losses): $(call obj_of,losses)
$(lib_mesh):   $(call obj_of,mesh)
$(APP_LIB):    $(APP_LIB_OBJ)
$(B)/lib%.a:
	@mkdir -p $(dir $@)
	rm -f $@ && ar rcs $@ $^

bin/valve: $(B)/obj/apps/valve/main.o $(APP_LIB) $(libs_app)
	@mkdir -p bin
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
bin/valve-mpi: $(B)/obj/apps/valve/main.o $(APP_LIB) $(libs_app)
	@mkdir -p bin
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
ifeq ($(SAN),1)
bin/valve-san: $(B)/obj/apps/valve/main.o $(APP_LIB) $(libs_app)
	@mkdir -p bin
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
endif

# tests/test_<layer>_*.c -> that layer's libraries; test_app_* -> everything. test_app_optable
# links every object of every layer (whole archives) to check the table of ops is complete.
layer_of = $(word 2,$(subst _, ,$(notdir $(1))))
libs_for = $(if $(filter app,$(call layer_of,$(1))),$(APP_LIB) $(libs_app),$(libs_$(call layer_of,$(1))))
WHOLE   := -Wl,--whole-archive
NOWHOLE := -Wl,--no-whole-archive
link_libs = $(if $(filter test_app_optable,$(1)),$(WHOLE) $(call libs_for,$(1)) $(NOWHOLE),$(call libs_for,$(1)))
.SECONDEXPANSION:
$(B)/tests/%: tests/%.c tests/testutil.h $$(call libs_for,$$*)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -o $@ $< $(call link_libs,$*) $(LDFLAGS) $(LDLIBS) -lcmocka
# the replay of the fuzz corpora compiles the harnesses in
$(B)/tests/test_app_replay: $(wildcard tests/fuzz/*.c tests/fuzz/*.h)
# The examples use only the installed API (#include <hexgrad/hexgrad.h>): in the tree,
# $(B)/include/hexgrad is a link to the source root, which has the installed layout;
# tests/install_check.sh builds them against a real installation through pkg-config.
$(B)/include/hexgrad:
	@mkdir -p $(dir $@)
	ln -sfn $(CURDIR) $@
$(B)/examples/%: examples/%.c $(libs_app) | $(B)/include/hexgrad
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -I$(B)/include -o $@ $< $(libs_app) $(LDFLAGS) $(LDLIBS)

$(B)/bench/%: bench/%.c $(APP_LIB) $(libs_app)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -o $@ $< $(APP_LIB) $(libs_app) $(LDFLAGS) $(LDLIBS)

# Tests run from the project root (fixtures under tests/fixtures); tests/run_tests.sh sets
# their environment (OpenBLAS on one thread, passive OpenMP waiting, sanitizer options).
test: $(TEST_BIN) $(if $(APP_SRC),$(VALVE_BIN))
ifeq ($(MPI),1)
	@bash tests/run_mpi_tests.sh $(B) $(TEST_BIN)
else
	@bash tests/run_tests.sh $(B) $(TEST_BIN)
endif
# (not .PHONY: make applies no pattern rule to a phony target; a literal % in a pattern
# rule's prerequisites would be replaced by the stem, hence $(PERCENT))
PERCENT := %
test-%: $$(filter $(B)/tests/test_$$*_$$(PERCENT),$(TEST_BIN))
	@bash tests/run_tests.sh $(B) $^

check:
	$(MAKE) test
	$(MAKE) SAN=1 test
	$(MAKE) MPI=1 test

bench: $(BENCH_BIN)
ifeq ($(MPI),1)
	@bash tests/run_mpi_tests.sh --bench $(BENCH_BIN)
else
	@for b in $(BENCH_BIN); do OPENBLAS_NUM_THREADS=1 OMP_WAIT_POLICY=$${OMP_WAIT_POLICY:-passive} $$b || exit 1; done
endif

# make fuzz: build the harnesses with clang (-fsanitize=fuzzer,address,undefined) and run each
# in turn for FUZZ_RUNS executions, seeded from its corpus tests/fuzz/<reader>/ (new inputs go to
# build-fuzz/corpus/<reader>/, crashes to build-fuzz/crash-*); see tests/fuzz/README.md.
FUZZ_READERS := inp vtk vtu nifti safetensors checkpoint config landmarks manifest cli
FUZZ_RUNS ?= 1000000
FUZZ_BIN = $(patsubst %,build-fuzz/fuzz/fuzz_%,$(FUZZ_READERS))
.PHONY: fuzz fuzz-build
fuzz-build:
	$(MAKE) FUZZ=1 $(FUZZ_BIN)
fuzz: fuzz-build
	@for r in $(FUZZ_READERS); do mkdir -p build-fuzz/corpus/$$r && echo "== fuzz_$$r" && \
	  OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 build-fuzz/fuzz/fuzz_$$r -runs=$(FUZZ_RUNS) \
	    -max_len=$$(cat tests/fuzz/$$r.max_len) -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
	    -artifact_prefix=build-fuzz/crash-$$r- build-fuzz/corpus/$$r tests/fuzz/$$r || exit 1; done
ifeq ($(FUZZ),1)
build-fuzz/fuzz/fuzz_%: tests/fuzz/fuzz_%.c tests/fuzz/fuzz_common.h $(APP_LIB) $(libs_app)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -fsanitize=fuzzer -o $@ $< $(APP_LIB) $(libs_app) $(LDFLAGS) $(LDLIBS)
endif

valgrind: $(TEST_BIN) $(if $(APP_SRC),$(VALVE_BIN))
	@VALGRIND=1 bash tests/run_tests.sh $(B) $(TEST_BIN)

# ---- the installable library: make install PREFIX=P (default /usr/local), make uninstall ----
# P/lib/libhexgrad.a (every object of tensor/ nn/ losses/ mesh/ and its units), P/lib/libhexgrad.so
# (soname libhexgrad.so.$(HG_SOVERSION), from build-pic/) with libhexgrad_omp.so.$(HG_SOVERSION)
# (lib/omp_passive.c: idle OpenMP threads sleep), P/include/hexgrad/ (hexgrad.h and the public
# headers in the source layout; their includes are relative, so -I P/include is enough; the
# op-author API is hexgrad/tensor/op.h) and P/lib/pkgconfig/hexgrad.pc. DESTDIR is honoured.
PREFIX  ?= /usr/local
DESTDIR ?=
HG_VERSION   := 0.1.0
HG_SOVERSION := 0
HG_HEADERS := hexgrad.h \
  $(addprefix tensor/,tensor.h arena.h error.h rng.h params.h optim.h gradcheck.h atomic_file.h \
                      op.h ops_enum.h ops.def) \
  $(addprefix nn/,nn.h module.h unet.h gcn.h bspline.h checkpoint.h trainer.h) losses/losses.h \
  $(addprefix mesh/,mesh.h topology.h model.h quality.h io.h extrude.h) \
  $(addprefix mesh/image/,volume.h dicom.h preprocess.h deform.h render.h) mesh/fea/fea.h
LIB_OBJ := $(foreach l,$(LAYERS),$(call obj_of,$(l)))
HG_SO   := libhexgrad.so.$(HG_VERSION)
HG_OMP_SO := libhexgrad_omp.so.$(HG_SOVERSION)
$(B)/libhexgrad.a: $(LIB_OBJ)
# libhexgrad_omp.so comes last among libhexgrad.so's DT_NEEDED, after libgomp (named with
# -lgomp: -fopenmp would append it behind), and needs only libc: see lib/omp_passive.c for
# why that makes its constructor run before libgomp's.
$(B)/$(HG_OMP_SO): lib/omp_passive.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -shared -Wl,-soname,$(HG_OMP_SO) -o $@ $<
# lib/hexgrad.map: libhexgrad.so exports the hg_* names only (not the C++ standard library's
# template instances that mesh/image/dicom.cc makes).
$(B)/$(HG_SO): $(LIB_OBJ) $(B)/obj/lib/omp_restore.o $(B)/$(HG_OMP_SO) lib/hexgrad.map
	$(CC) -shared -Wl,-soname,libhexgrad.so.$(HG_SOVERSION) -Wl,-rpath,'$$ORIGIN' -o $@ \
	  -Wl,--version-script=lib/hexgrad.map \
	  $(LIB_OBJ) $(B)/obj/lib/omp_restore.o -Wl,--no-undefined $(LDSAN) $(LDLIBS) \
	  -Wl,--no-as-needed -lgomp $(B)/$(HG_OMP_SO)

.PHONY: lib lib-shared install uninstall install-check
lib: $(B)/libhexgrad.a lib-shared
lib-shared:
	$(MAKE) PIC=1 SAN=0 build-pic/$(HG_SO)
install: lib
	install -d $(DESTDIR)$(PREFIX)/lib/pkgconfig $(DESTDIR)$(PREFIX)/include/hexgrad
	install -m 644 $(B)/libhexgrad.a $(DESTDIR)$(PREFIX)/lib/
	install -m 755 build-pic/$(HG_SO) build-pic/$(HG_OMP_SO) $(DESTDIR)$(PREFIX)/lib/
	ln -sf $(HG_SO) $(DESTDIR)$(PREFIX)/lib/libhexgrad.so.$(HG_SOVERSION)
	ln -sf libhexgrad.so.$(HG_SOVERSION) $(DESTDIR)$(PREFIX)/lib/libhexgrad.so
	for h in $(HG_HEADERS); do install -D -m 644 $$h $(DESTDIR)$(PREFIX)/include/hexgrad/$$h || exit 1; done
	sed -e 's|@PREFIX@|$(PREFIX)|' -e 's|@VERSION@|$(HG_VERSION)|' lib/hexgrad.pc.in \
	  > $(DESTDIR)$(PREFIX)/lib/pkgconfig/hexgrad.pc
uninstall:
	rm -f $(addprefix $(DESTDIR)$(PREFIX)/lib/,libhexgrad.a $(HG_SO) $(HG_OMP_SO) \
	  libhexgrad.so.$(HG_SOVERSION) libhexgrad.so pkgconfig/hexgrad.pc)
	rm -rf $(DESTDIR)$(PREFIX)/include/hexgrad
# install into a temporary prefix and use it as a program outside the tree would
install-check:
	bash tests/install_check.sh

clean:
	rm -rf build build-san build-pic bin

# (test binaries are compiled from source in one step: their .d files sit beside them)
-include $(shell find $(B)/obj $(B)/tests -name '*.d' 2>/dev/null)
