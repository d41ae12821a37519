/* The C interface between rar-eval and librar_clip_torch.so, the one shared object that
 * links libtorch. libtorch and its ~280 shared-library dependencies cost about 0.45 s at
 * every process start; loading them with dlopen only when CLIP runs keeps every other
 * command fast. Plain C so that no C++ object or exception crosses the boundary.
 *
 * Every function that can fail returns NULL or 0 on success and otherwise a message
 * allocated with malloc (free it with the table's free_message). */
#ifndef RAR_TORCH_PLUGIN_ABI_H
#define RAR_TORCH_PLUGIN_ABI_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define RAR_TORCH_PLUGIN_ABI_VERSION 1
#define RAR_TORCH_PLUGIN_ENTRY "rar_torch_plugin_v1"

typedef struct RarTorchModel RarTorchModel;

typedef struct RarTorchPlugin {
  int abi_version; /* RAR_TORCH_PLUGIN_ABI_VERSION */

  /* Loads a TorchScript archive on the CPU, re-points CUDA device constants and half casts
   * of a GPU-traced checkpoint at the CPU and float, and puts it in eval mode. */
  char* (*load)(const char* path, RarTorchModel** model);
  void (*release)(RarTorchModel* model);
  /* 1 when the module has a method of that name. */
  int (*has_method)(const RarTorchModel* model, const char* method);

  /* Runs a method on one input tensor (float32 when is_int64 is 0, else int64) of the given
   * shape and returns its result as a row-major float32 matrix of *rows x *cols, allocated
   * with malloc (free with free_buffer). A result that is not 2-D is an error. */
  char* (*run)(RarTorchModel* model, const char* method, const void* input, int is_int64,
               const int64_t* shape, int ndim, float** out, int64_t* rows, int64_t* cols);

  /* CLIP's reference preprocessing of 8-bit RGB (row-major, width*height*3 bytes) into
   * out[3 * 224 * 224], channel-major. */
  char* (*clip_preprocess)(const uint8_t* rgb, int width, int height, float* out);

  void (*free_buffer)(float* buffer);
  void (*free_message)(char* message);
} RarTorchPlugin;

/* The one exported symbol. */
typedef const RarTorchPlugin* (*RarTorchPluginEntry)(void);

#ifdef __cplusplus
}
#endif

#endif
