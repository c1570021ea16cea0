/* hexgrad: the umbrella header of the installed library, #include <hexgrad/hexgrad.h>.
 *
 * Tensors and reverse-mode autograd (tensor/), layers (nn/), geometry losses (losses/) and
 * meshes (mesh/), images (mesh/image/) and FE decks (mesh/fea/). Build a program with
 *     cc prog.c $(pkg-config --cflags --libs hexgrad)
 * (README, "Use hexgrad from your own program").
 *
 * Writing a new differentiable op (graph nodes, hg_record, the table of ops) needs the
 * op-author API as well: #include <hexgrad/tensor/op.h>, which this header leaves out. */
#ifndef HEXGRAD_H
#define HEXGRAD_H
#include "tensor/tensor.h"
#include "tensor/arena.h"
#include "tensor/error.h"
#include "tensor/rng.h"
#include "tensor/params.h"
#include "tensor/optim.h"
#include "tensor/gradcheck.h"
#include "tensor/atomic_file.h"
#include "nn/nn.h"
#include "nn/module.h"
#include "nn/unet.h"
#include "nn/gcn.h"
#include "nn/bspline.h"
#include "nn/checkpoint.h"
#include "nn/trainer.h"
#include "losses/losses.h"
#include "mesh/mesh.h"
#include "mesh/topology.h"
#include "mesh/model.h"
#include "mesh/quality.h"
#include "mesh/io.h"
#include "mesh/extrude.h"
#include "mesh/image/volume.h"
#include "mesh/image/dicom.h"
#include "mesh/image/preprocess.h"
#include "mesh/image/deform.h"
#include "mesh/image/render.h"
#include "mesh/fea/fea.h"
#endif
