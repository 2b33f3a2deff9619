// Types of salad-web/worker (worker-client.js).
import type {
  EditRequest, EditResult, GenerateRequest, GeneratorOptions, InpaintRequest, Limits, Motion, RunOptions,
  StepCallback, TimelineRequest,
} from "./salad.js";

export interface WorkerGeneratorOptions extends GeneratorOptions {
  /** 2: a second worker computes half of each guided step (default on the CPU backend with 2+ cores); 1: one worker. */
  workers?: 1 | 2;
  /** A worker running salad-web's worker.js, if the bundler needs it made elsewhere. */
  worker?: Worker;
}

export declare class WorkerGenerator {
  static fromUrl(base: string, options?: WorkerGeneratorOptions): Promise<WorkerGenerator>;
  static clearCache(): Promise<boolean>;
  readonly backend: "webgpu" | "cpu";
  readonly backendReason: string;
  readonly limits: Limits;
  generate(request: GenerateRequest, progress?: StepCallback | RunOptions): Promise<Motion>;
  generateBatch(requests: GenerateRequest[], progress?: StepCallback | RunOptions): Promise<Motion[]>;
  edit(request: EditRequest, progress?: StepCallback | RunOptions): Promise<EditResult>;
  inpaint(request: InpaintRequest, progress?: StepCallback | RunOptions): Promise<Motion>;
  timeline(request: TimelineRequest, progress?: StepCallback | RunOptions): Promise<Motion>;
  words(prompt: string): Promise<string[]>;
  workers(): Promise<1 | 2>;
  reflect(motion: Motion): Promise<Motion>;
  motionFromBvh(file: Uint8Array | ArrayBuffer | string, name?: string): Promise<Motion>;
  cancel(): void;
  terminate(): void;
}
