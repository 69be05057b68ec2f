// A Vulkan compute context: instance, one device and queue, and the few objects the
// forward model needs (buffers, pipelines, one-shot command buffers). Errors become
// fitmat::Error of kind `device` with what failed and, where it helps, how to fix it.
#pragma once

#include <vulkan/vulkan.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <vector>

namespace fitmat::vk {

struct DeviceInfo {
    std::string name;
    VkPhysicalDeviceType type = VK_PHYSICAL_DEVICE_TYPE_OTHER;
    bool hardware() const { return type == VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU || type == VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU; }
};

// Devices the loader reports; empty when there is no driver. Never throws.
std::vector<DeviceInfo> list_devices();

class Context;

// A host-visible, coherent storage buffer (on lavapipe all memory is host memory).
class Buffer {
public:
    Buffer(Context &ctx, std::size_t bytes);
    ~Buffer();
    Buffer(const Buffer &) = delete;
    Buffer &operator=(const Buffer &) = delete;
    VkBuffer handle() const { return buffer_; }
    std::size_t size() const { return bytes_; }
    void *data() const { return mapped_; }
    void write(const void *src, std::size_t bytes, std::size_t offset = 0);

private:
    Context &ctx_;
    VkBuffer buffer_ = VK_NULL_HANDLE;
    VkDeviceMemory memory_ = VK_NULL_HANDLE;
    void *mapped_ = nullptr;
    std::size_t bytes_ = 0;
};

// A buffer, or a range of one, bound to a descriptor.
// `format` is the texel format where the binding is a uniform texel buffer.
struct BufferView {
    BufferView(Buffer *b) : buffer(b) {}
    BufferView(Buffer *b, std::size_t off, std::size_t len) : buffer(b), offset(off), range(len) {}
    BufferView(Buffer *b, VkFormat f, std::size_t len) : buffer(b), range(len), format(f) {}
    Buffer *buffer;
    std::size_t offset = 0, range = VK_WHOLE_SIZE;
    VkFormat format = VK_FORMAT_UNDEFINED;
};

// A compute pipeline with `bindings` buffers (storage buffers, except those whose bit is
// set in `uniform_mask`: uniform buffers, or in `texel_mask`: uniform texel buffers), push
// constants, and optional 32-bit specialisation constants (constant_id 0, 1, ...).
class Pipeline {
public:
    Pipeline(Context &ctx, std::span<const std::uint32_t> spirv, int bindings, std::uint32_t push_bytes,
             std::span<const std::uint32_t> specialization = {}, std::uint32_t uniform_mask = 0, std::uint32_t texel_mask = 0);
    ~Pipeline();
    Pipeline(const Pipeline &) = delete;
    Pipeline &operator=(const Pipeline &) = delete;
    // Records binding the buffers, pushing constants and a dispatch of groups x, y.
    void record(VkCommandBuffer cmd, std::span<const BufferView> buffers, const void *push, std::uint32_t gx, std::uint32_t gy);

private:
    VkDescriptorType type(int binding) const;
    void release_views(std::size_t set);
    Context &ctx_;
    int bindings_;
    std::uint32_t push_bytes_;
    std::uint32_t uniform_mask_, texel_mask_;
    VkShaderModule module_ = VK_NULL_HANDLE;
    VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
    VkPipelineLayout layout_ = VK_NULL_HANDLE;
    VkPipeline pipeline_ = VK_NULL_HANDLE;
    VkDescriptorPool pool_ = VK_NULL_HANDLE;
    std::vector<VkDescriptorSet> sets_;  // one per record() since the last reset
    std::vector<std::vector<VkBufferView>> views_;  // each set's texel-buffer views, kept until the set is reused
    std::size_t next_set_ = 0;
    friend class Context;
public:
    void reset_sets() { next_set_ = 0; }
};

class Context {
public:
    // device_index < 0 picks the best device (discrete, integrated, virtual, CPU).
    Context(int device_index, bool validation);
    ~Context();
    Context(const Context &) = delete;
    Context &operator=(const Context &) = delete;

    const DeviceInfo &info() const { return info_; }
    VkDevice device() const { return device_; }
    std::uint32_t memory_type(std::uint32_t bits, VkMemoryPropertyFlags flags) const;
    std::uint32_t max_groups_x() const { return max_groups_[0]; }
    std::uint32_t max_groups_y() const { return max_groups_[1]; }
    std::size_t uniform_alignment() const { return uniform_alignment_; }
    std::size_t max_texel_elements() const { return max_texel_elements_; }
    std::size_t max_uniform_range() const { return max_uniform_range_; }

    VkCommandBuffer begin();                 // a one-shot command buffer
    void barrier(VkCommandBuffer cmd);       // compute writes -> compute reads
    void submit_and_wait(VkCommandBuffer cmd);

    // Messages of the validation layers since creation (empty without validation).
    std::vector<std::string> messages() const;
    void add_message(std::string m);

private:
    void init(int device_index, bool validation);
    void release();
    VkInstance instance_ = VK_NULL_HANDLE;
    VkDebugUtilsMessengerEXT messenger_ = VK_NULL_HANDLE;
    VkPhysicalDevice physical_ = VK_NULL_HANDLE;
    VkDevice device_ = VK_NULL_HANDLE;
    VkQueue queue_ = VK_NULL_HANDLE;
    VkCommandPool pool_ = VK_NULL_HANDLE;
    VkFence fence_ = VK_NULL_HANDLE;
    VkPhysicalDeviceMemoryProperties memory_{};
    std::uint32_t max_groups_[3] = {65535, 65535, 65535};
    std::size_t uniform_alignment_ = 256, max_uniform_range_ = 16384, max_texel_elements_ = 65536;
    DeviceInfo info_;
    mutable std::mutex messages_mutex_;
    std::vector<std::string> messages_;
};

// Throws fitmat::Error(device) when r is not VK_SUCCESS.
void check(VkResult r, const char *what);

} // namespace fitmat::vk
