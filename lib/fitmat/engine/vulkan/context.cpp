#include <fitmat/engine/vulkan/context.h>
#include <fitmat/core/error.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string>

namespace fitmat::vk {

namespace {

const char *kInstallHint =
    "install a Vulkan driver: on Debian `apt-get install mesa-vulkan-drivers` (lavapipe runs on the CPU), "
    "or your GPU vendor's driver; `vulkaninfo --summary` lists what the loader sees";

const char *result_name(VkResult r) {
    switch (r) {
    case VK_ERROR_OUT_OF_HOST_MEMORY: return "out of host memory";
    case VK_ERROR_OUT_OF_DEVICE_MEMORY: return "out of device memory";
    case VK_ERROR_INITIALIZATION_FAILED: return "initialization failed";
    case VK_ERROR_DEVICE_LOST: return "device lost";
    case VK_ERROR_LAYER_NOT_PRESENT: return "layer not present";
    case VK_ERROR_EXTENSION_NOT_PRESENT: return "extension not present";
    case VK_ERROR_INCOMPATIBLE_DRIVER: return "no compatible driver";
    default: return "error";
    }
}

VKAPI_ATTR VkBool32 VKAPI_CALL on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity, VkDebugUtilsMessageTypeFlagsEXT,
                                          const VkDebugUtilsMessengerCallbackDataEXT *data, void *user) {
    if (severity >= VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT)
        static_cast<Context *>(user)->add_message(data && data->pMessage ? data->pMessage : "(no text)");
    return VK_FALSE;
}

bool has_layer(const char *name) {
    std::uint32_t n = 0;
    vkEnumerateInstanceLayerProperties(&n, nullptr);
    std::vector<VkLayerProperties> layers(n);
    vkEnumerateInstanceLayerProperties(&n, layers.data());
    return std::any_of(layers.begin(), layers.end(), [&](auto &l) { return std::strcmp(l.layerName, name) == 0; });
}

int rank(VkPhysicalDeviceType t) {
    switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return 0;
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return 1;
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return 2;
    case VK_PHYSICAL_DEVICE_TYPE_CPU: return 3;
    default: return 4;
    }
}

VkInstance create_instance(bool validation, bool debug_utils) {
    VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
    app.pApplicationName = "fitmat";
    app.apiVersion = VK_API_VERSION_1_1;
    const char *layer = "VK_LAYER_KHRONOS_validation";
    const char *ext = VK_EXT_DEBUG_UTILS_EXTENSION_NAME;
    VkInstanceCreateInfo ci{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
    ci.pApplicationInfo = &app;
    if (validation) {
        ci.enabledLayerCount = 1;
        ci.ppEnabledLayerNames = &layer;
    }
    if (debug_utils) {
        ci.enabledExtensionCount = 1;
        ci.ppEnabledExtensionNames = &ext;
    }
    VkInstance instance = VK_NULL_HANDLE;
    VkResult r = vkCreateInstance(&ci, nullptr, &instance);
    if (r != VK_SUCCESS) return VK_NULL_HANDLE;
    return instance;
}

} // namespace

namespace {

// Fault injection for the tests (docs/capi.md, "Devices"): FITMAT_VULKAN_FAULT=NAME[@N]
// makes the Nth call (1 when N is left out) whose description contains NAME ("allocating",
// "dispatch") fail as out of device memory or as a lost device, the two failures a real GPU
// gives that lavapipe never does, and every later one too.
struct Fault {
    std::string name;
    long long at = 1;
    std::atomic<long long> seen{0};
    Fault() {
        const char *env = std::getenv("FITMAT_VULKAN_FAULT");
        if (!env || !*env) return;
        name = env;
        if (auto p = name.find('@'); p != std::string::npos) {
            at = std::max(1LL, std::atoll(name.c_str() + p + 1));
            name.resize(p);
        }
    }
    bool fires(const char *what) {
        return !name.empty() && std::strstr(what, name.c_str()) && ++seen >= at;
    }
};

} // namespace

void check(VkResult r, const char *what) {
    static Fault fault;
    if (r == VK_SUCCESS && fault.fires(what))
        r = std::strstr(what, "alloc") ? VK_ERROR_OUT_OF_DEVICE_MEMORY : VK_ERROR_DEVICE_LOST;
    if (r != VK_SUCCESS)
        throw Error(ErrorKind::device, std::string("Vulkan: ") + what + " failed (" + result_name(r) + ", " + std::to_string(int(r)) + ")");
}

std::vector<DeviceInfo> list_devices() {
    std::vector<DeviceInfo> out;
    VkInstance instance = create_instance(false, false);
    if (!instance) return out;
    std::uint32_t n = 0;
    vkEnumeratePhysicalDevices(instance, &n, nullptr);
    std::vector<VkPhysicalDevice> devs(n);
    vkEnumeratePhysicalDevices(instance, &n, devs.data());
    for (auto d : devs) {
        VkPhysicalDeviceProperties p;
        vkGetPhysicalDeviceProperties(d, &p);
        out.push_back({p.deviceName, p.deviceType});
    }
    vkDestroyInstance(instance, nullptr);
    return out;
}

Context::Context(int device_index, bool validation) {
    try {
        init(device_index, validation);
    } catch (...) {
        release();
        throw;
    }
}

void Context::init(int device_index, bool validation) {
    if (validation && !has_layer("VK_LAYER_KHRONOS_validation"))
        throw Error(ErrorKind::device, "Vulkan: validation requested but VK_LAYER_KHRONOS_validation is not installed "
                                       "(Debian: apt-get install vulkan-validationlayers)");
    instance_ = create_instance(validation, validation);
    if (!instance_) throw Error(ErrorKind::device, std::string("Vulkan: no instance could be created; ") + kInstallHint);
    if (validation) {
        auto create = reinterpret_cast<PFN_vkCreateDebugUtilsMessengerEXT>(vkGetInstanceProcAddr(instance_, "vkCreateDebugUtilsMessengerEXT"));
        VkDebugUtilsMessengerCreateInfoEXT mi{VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT};
        mi.messageSeverity = VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT | VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
        mi.messageType = VK_DEBUG_UTILS_MESSAGE_TYPE_GENERAL_BIT_EXT | VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT |
                         VK_DEBUG_UTILS_MESSAGE_TYPE_PERFORMANCE_BIT_EXT;
        mi.pfnUserCallback = on_message;
        mi.pUserData = this;
        if (create) check(create(instance_, &mi, nullptr, &messenger_), "creating the debug messenger");
    }
    std::uint32_t n = 0;
    vkEnumeratePhysicalDevices(instance_, &n, nullptr);
    std::vector<VkPhysicalDevice> devs(n);
    vkEnumeratePhysicalDevices(instance_, &n, devs.data());
    if (devs.empty()) {
        throw Error(ErrorKind::device, std::string("Vulkan: no device found; ") + kInstallHint);
    }
    if (device_index >= static_cast<int>(devs.size())) {
        throw Error(ErrorKind::device, "Vulkan: device index " + std::to_string(device_index) + " does not exist (" +
                                       std::to_string(devs.size()) + " found)");
    }
    if (device_index < 0) {
        std::stable_sort(devs.begin(), devs.end(), [](VkPhysicalDevice a, VkPhysicalDevice b) {
            VkPhysicalDeviceProperties pa, pb;
            vkGetPhysicalDeviceProperties(a, &pa);
            vkGetPhysicalDeviceProperties(b, &pb);
            return rank(pa.deviceType) < rank(pb.deviceType);
        });
        device_index = 0;
    }
    physical_ = devs[device_index];
    VkPhysicalDeviceProperties props;
    vkGetPhysicalDeviceProperties(physical_, &props);
    info_ = {props.deviceName, props.deviceType};
    std::copy(props.limits.maxComputeWorkGroupCount, props.limits.maxComputeWorkGroupCount + 3, max_groups_);
    uniform_alignment_ = std::max<std::size_t>(16, props.limits.minUniformBufferOffsetAlignment);
    max_uniform_range_ = props.limits.maxUniformBufferRange;
    max_texel_elements_ = props.limits.maxTexelBufferElements;
    vkGetPhysicalDeviceMemoryProperties(physical_, &memory_);

    std::uint32_t qn = 0;
    vkGetPhysicalDeviceQueueFamilyProperties(physical_, &qn, nullptr);
    std::vector<VkQueueFamilyProperties> qf(qn);
    vkGetPhysicalDeviceQueueFamilyProperties(physical_, &qn, qf.data());
    std::uint32_t family = UINT32_MAX;
    for (std::uint32_t i = 0; i < qn && family == UINT32_MAX; ++i)
        if (qf[i].queueFlags & VK_QUEUE_COMPUTE_BIT) family = i;
    if (family == UINT32_MAX) {
        throw Error(ErrorKind::device, "Vulkan: device '" + info_.name + "' has no compute queue");
    }
    float priority = 1.0f;
    VkDeviceQueueCreateInfo qi{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    qi.queueFamilyIndex = family;
    qi.queueCount = 1;
    qi.pQueuePriorities = &priority;
    VkDeviceCreateInfo di{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    di.queueCreateInfoCount = 1;
    di.pQueueCreateInfos = &qi;
    check(vkCreateDevice(physical_, &di, nullptr, &device_), "creating the device");
    vkGetDeviceQueue(device_, family, 0, &queue_);
    VkCommandPoolCreateInfo pi{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pi.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
    pi.queueFamilyIndex = family;
    check(vkCreateCommandPool(device_, &pi, nullptr, &pool_), "creating a command pool");
    VkFenceCreateInfo fi{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    check(vkCreateFence(device_, &fi, nullptr, &fence_), "creating a fence");
}

Context::~Context() { release(); }

void Context::release() {
    if (device_) {
        vkDeviceWaitIdle(device_);
        if (fence_) vkDestroyFence(device_, fence_, nullptr);
        if (pool_) vkDestroyCommandPool(device_, pool_, nullptr);
        vkDestroyDevice(device_, nullptr);
        device_ = VK_NULL_HANDLE;
    }
    if (messenger_) {
        auto destroy = reinterpret_cast<PFN_vkDestroyDebugUtilsMessengerEXT>(vkGetInstanceProcAddr(instance_, "vkDestroyDebugUtilsMessengerEXT"));
        if (destroy) destroy(instance_, messenger_, nullptr);
        messenger_ = VK_NULL_HANDLE;
    }
    if (instance_) vkDestroyInstance(instance_, nullptr);
    instance_ = VK_NULL_HANDLE;
}

std::uint32_t Context::memory_type(std::uint32_t bits, VkMemoryPropertyFlags flags) const {
    for (std::uint32_t i = 0; i < memory_.memoryTypeCount; ++i)
        if ((bits & (1u << i)) && (memory_.memoryTypes[i].propertyFlags & flags) == flags) return i;
    throw Error(ErrorKind::device, "Vulkan: no host-visible coherent memory type");
}

VkCommandBuffer Context::begin() {
    VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    ai.commandPool = pool_;
    ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    ai.commandBufferCount = 1;
    VkCommandBuffer cmd;
    check(vkAllocateCommandBuffers(device_, &ai, &cmd), "allocating a command buffer");
    VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    bi.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
    check(vkBeginCommandBuffer(cmd, &bi), "beginning a command buffer");
    return cmd;
}

void Context::barrier(VkCommandBuffer cmd) {
    VkMemoryBarrier mb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
    mb.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT;
    mb.dstAccessMask = VK_ACCESS_SHADER_READ_BIT;
    vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, 0, 1, &mb, 0, nullptr, 0, nullptr);
}

void Context::submit_and_wait(VkCommandBuffer cmd) {
    VkResult r = vkEndCommandBuffer(cmd);
    if (r == VK_SUCCESS) {
        VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
        si.commandBufferCount = 1;
        si.pCommandBuffers = &cmd;
        r = vkQueueSubmit(queue_, 1, &si, fence_);
        if (r == VK_SUCCESS) r = vkWaitForFences(device_, 1, &fence_, VK_TRUE, UINT64_MAX);
        vkResetFences(device_, 1, &fence_);
    }
    vkFreeCommandBuffers(device_, pool_, 1, &cmd);
    check(r, "running a dispatch");
}

std::vector<std::string> Context::messages() const {
    std::lock_guard lock(messages_mutex_);
    return messages_;
}

void Context::add_message(std::string m) {
    std::lock_guard lock(messages_mutex_);
    messages_.push_back(std::move(m));
}

Buffer::Buffer(Context &ctx, std::size_t bytes) : ctx_(ctx), bytes_(std::max<std::size_t>(bytes, 16)) {
    VkBufferCreateInfo bi{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
    bi.size = bytes_;
    bi.usage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT | VK_BUFFER_USAGE_UNIFORM_TEXEL_BUFFER_BIT;
    bi.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
    check(vkCreateBuffer(ctx.device(), &bi, nullptr, &buffer_), "creating a buffer");
    VkMemoryRequirements req;
    vkGetBufferMemoryRequirements(ctx.device(), buffer_, &req);
    VkMemoryAllocateInfo ai{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    ai.allocationSize = req.size;
    try {
        ai.memoryTypeIndex = ctx.memory_type(req.memoryTypeBits, VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
        check(vkAllocateMemory(ctx.device(), &ai, nullptr, &memory_), "allocating buffer memory");
        check(vkBindBufferMemory(ctx.device(), buffer_, memory_, 0), "binding buffer memory");
        check(vkMapMemory(ctx.device(), memory_, 0, VK_WHOLE_SIZE, 0, &mapped_), "mapping buffer memory");
    } catch (...) {
        if (memory_) vkFreeMemory(ctx.device(), memory_, nullptr);
        vkDestroyBuffer(ctx.device(), buffer_, nullptr);
        throw;
    }
}

Buffer::~Buffer() {
    if (mapped_) vkUnmapMemory(ctx_.device(), memory_);
    if (memory_) vkFreeMemory(ctx_.device(), memory_, nullptr);
    if (buffer_) vkDestroyBuffer(ctx_.device(), buffer_, nullptr);
}

void Buffer::write(const void *src, std::size_t bytes, std::size_t offset) {
    if (offset + bytes > bytes_) throw Error(ErrorKind::internal, "Vulkan buffer write out of range");
    if (bytes) std::memcpy(static_cast<char *>(mapped_) + offset, src, bytes);
}

Pipeline::Pipeline(Context &ctx, std::span<const std::uint32_t> spirv, int bindings, std::uint32_t push_bytes,
                   std::span<const std::uint32_t> specialization, std::uint32_t uniform_mask, std::uint32_t texel_mask)
    : ctx_(ctx), bindings_(bindings), push_bytes_(push_bytes), uniform_mask_(uniform_mask), texel_mask_(texel_mask) {
    VkDevice dev = ctx.device();
    VkShaderModuleCreateInfo mi{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
    mi.codeSize = spirv.size_bytes();
    mi.pCode = spirv.data();
    check(vkCreateShaderModule(dev, &mi, nullptr, &module_), "creating a shader module");
    std::vector<VkDescriptorSetLayoutBinding> b(bindings);
    for (int i = 0; i < bindings; ++i)
        b[i] = {std::uint32_t(i), type(i), 1, VK_SHADER_STAGE_COMPUTE_BIT, nullptr};
    VkDescriptorSetLayoutCreateInfo li{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
    li.bindingCount = std::uint32_t(bindings);
    li.pBindings = b.data();
    check(vkCreateDescriptorSetLayout(dev, &li, nullptr, &set_layout_), "creating a descriptor set layout");
    VkPushConstantRange pr{VK_SHADER_STAGE_COMPUTE_BIT, 0, push_bytes};
    VkPipelineLayoutCreateInfo pli{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
    pli.setLayoutCount = 1;
    pli.pSetLayouts = &set_layout_;
    pli.pushConstantRangeCount = 1;
    pli.pPushConstantRanges = &pr;
    check(vkCreatePipelineLayout(dev, &pli, nullptr, &layout_), "creating a pipeline layout");
    std::vector<VkSpecializationMapEntry> entries(specialization.size());
    for (std::uint32_t i = 0; i < entries.size(); ++i) entries[i] = {i, i * 4u, 4u};
    VkSpecializationInfo spec{std::uint32_t(entries.size()), entries.data(), specialization.size_bytes(), specialization.data()};
    VkComputePipelineCreateInfo ci{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
    ci.stage = {VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO, nullptr, 0, VK_SHADER_STAGE_COMPUTE_BIT, module_, "main",
                specialization.empty() ? nullptr : &spec};
    ci.layout = layout_;
    check(vkCreateComputePipelines(dev, VK_NULL_HANDLE, 1, &ci, nullptr, &pipeline_), "creating a compute pipeline");
    constexpr std::uint32_t kSets = 64;
    VkDescriptorPoolSize ps[3] = {{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, std::uint32_t(bindings) * kSets},
                                  {VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER, std::uint32_t(bindings) * kSets},
                                  {VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER, std::uint32_t(bindings) * kSets}};
    VkDescriptorPoolCreateInfo dpi{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
    dpi.maxSets = kSets;
    dpi.poolSizeCount = 3;
    dpi.pPoolSizes = ps;
    check(vkCreateDescriptorPool(dev, &dpi, nullptr, &pool_), "creating a descriptor pool");
    std::vector<VkDescriptorSetLayout> layouts(kSets, set_layout_);
    VkDescriptorSetAllocateInfo ai{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
    ai.descriptorPool = pool_;
    ai.descriptorSetCount = kSets;
    ai.pSetLayouts = layouts.data();
    sets_.resize(kSets);
    views_.resize(kSets);
    check(vkAllocateDescriptorSets(dev, &ai, sets_.data()), "allocating descriptor sets");
}

VkDescriptorType Pipeline::type(int i) const {
    if ((texel_mask_ >> i) & 1u) return VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER;
    return (uniform_mask_ >> i) & 1u ? VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER : VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
}

void Pipeline::release_views(std::size_t set) {
    for (VkBufferView v : views_[set]) vkDestroyBufferView(ctx_.device(), v, nullptr);
    views_[set].clear();
}

Pipeline::~Pipeline() {
    VkDevice dev = ctx_.device();
    for (std::size_t s = 0; s < views_.size(); ++s) release_views(s);
    if (pool_) vkDestroyDescriptorPool(dev, pool_, nullptr);
    if (pipeline_) vkDestroyPipeline(dev, pipeline_, nullptr);
    if (layout_) vkDestroyPipelineLayout(dev, layout_, nullptr);
    if (set_layout_) vkDestroyDescriptorSetLayout(dev, set_layout_, nullptr);
    if (module_) vkDestroyShaderModule(dev, module_, nullptr);
}

void Pipeline::record(VkCommandBuffer cmd, std::span<const BufferView> buffers, const void *push, std::uint32_t gx, std::uint32_t gy) {
    if (static_cast<int>(buffers.size()) != bindings_) throw Error(ErrorKind::internal, "Vulkan pipeline: wrong buffer count");
    if (next_set_ >= sets_.size()) throw Error(ErrorKind::internal, "Vulkan pipeline: too many dispatches in one submission");
    if (gx > ctx_.max_groups_x() || gy > ctx_.max_groups_y())
        throw Error(ErrorKind::device, "Vulkan: dispatch of " + std::to_string(gx) + " x " + std::to_string(gy) +
                                       " groups exceeds the device's limit");
    // A set is reused only after the submission that used it has completed (reset_sets
    // follows submit_and_wait), so its old texel views can go now.
    const std::size_t index = next_set_++;
    VkDescriptorSet set = sets_[index];
    release_views(index);
    std::vector<VkDescriptorBufferInfo> infos(bindings_);
    std::vector<VkBufferView> views(bindings_, VK_NULL_HANDLE);
    std::vector<VkWriteDescriptorSet> writes(bindings_);
    for (int i = 0; i < bindings_; ++i) {
        infos[i] = {buffers[i].buffer->handle(), buffers[i].offset, buffers[i].range};
        const VkDescriptorType t = type(i);
        if (t == VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER) {
            if (buffers[i].format == VK_FORMAT_UNDEFINED) throw Error(ErrorKind::internal, "Vulkan pipeline: texel binding without a format");
            VkBufferViewCreateInfo vi{VK_STRUCTURE_TYPE_BUFFER_VIEW_CREATE_INFO};
            vi.buffer = buffers[i].buffer->handle();
            vi.format = buffers[i].format;
            vi.offset = buffers[i].offset;
            vi.range = buffers[i].range;
            check(vkCreateBufferView(ctx_.device(), &vi, nullptr, &views[i]), "creating a texel buffer view");
            views_[index].push_back(views[i]);
        }
        writes[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET, nullptr, set, std::uint32_t(i), 0, 1, t,
                     nullptr, &infos[i], views[i] ? &views[i] : nullptr};
    }
    vkUpdateDescriptorSets(ctx_.device(), std::uint32_t(bindings_), writes.data(), 0, nullptr);
    vkCmdBindPipeline(cmd, VK_PIPELINE_BIND_POINT_COMPUTE, pipeline_);
    vkCmdBindDescriptorSets(cmd, VK_PIPELINE_BIND_POINT_COMPUTE, layout_, 0, 1, &set, 0, nullptr);
    vkCmdPushConstants(cmd, layout_, VK_SHADER_STAGE_COMPUTE_BIT, 0, push_bytes_, push);
    vkCmdDispatch(cmd, gx, gy, 1);
}

} // namespace fitmat::vk
