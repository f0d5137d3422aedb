// Schema of the pseudostereo ops (the one place they are defined) and the stub Python module `_C`.
//
// render / render_backward: csrc/{cpu,cuda}/render*; soft_argmin_upsample(_backward): csrc/{cpu,cuda}/regression*.
//
// Importing pseudostereo._C loads this library, whose static initialisers register the schemas below and
// the CPU / CUDA kernels (csrc/cpu/render_kernel.cpp, csrc/cuda/render_kernel.cu). The fake kernels and the
// autograd formula are registered from Python (pseudostereo/ops.py).
#include <Python.h>
#include <torch/library.h>

extern "C" {
// A module with no methods: the ops are reached through torch.ops.pseudostereo.
PyObject* PyInit__C(void) {
  static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_C", nullptr, -1, nullptr};
  return PyModule_Create(&module_def);
}
}

TORCH_LIBRARY(pseudostereo, m) {
  // image [B,C,H,W] floating, disparity [B,1,H,W] floating (same B,H,W, device).
  // Returns (rendered [B,C,H,W], rendered_disparity [B,1,H,W], hole [B,1,H,W] bool, valid [B,1,H,W] bool).
  m.def(
      "render(Tensor image, Tensor disparity, float baseline=1.0, int fill_iters=4) "
      "-> (Tensor rendered, Tensor rendered_disparity, Tensor hole, Tensor valid)");
  // Gradients of render with respect to image and disparity, the z-buffer winners held fixed.
  // grad_rendered may have 0 channels (the rendered image was not used); the result then has 0 channels.
  m.def(
      "render_backward(Tensor grad_rendered, Tensor grad_rendered_disparity, Tensor disparity, Tensor hole, "
      "Tensor valid, float baseline, int fill_iters) -> (Tensor grad_image, Tensor grad_disparity)");
  // cost [B,d,h,w] floating -> [B,1,H,W] (float32, float64 for float64 cost): trilinear upsampling to
  // [B,depth,H,W] (align_corners=False) and the soft-argmin over the depth planes, the volume never stored.
  m.def("soft_argmin_upsample(Tensor cost, int depth, int height, int width) -> Tensor");
  // Gradient of soft_argmin_upsample with respect to cost (in cost's dtype).
  m.def("soft_argmin_upsample_backward(Tensor grad, Tensor cost, int depth) -> Tensor");
}
